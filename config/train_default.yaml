# Our default: the robust residual DPG (docs/departures.md), trained on a class, not a list.
name: default
scenario_family: robust              # every batch draws its own scenario (learner/family.py)
train_scenarios: [anywhere]          # ignored with a scenario family (kept for the record)
num_users_range: [1, 100]
relocate_prob: 0.15                  # some batches see the users jump mid-episode
val_scenario: [homogeneous, heterogeneous, anywhere]   # one fixed set of val_episodes each
val_family: 6                        # plus 6 fixed scenarios drawn from the training class
val_select: margin_es                # keep the policy whose worst margin over the baseline is best
val_baseline: es_filtered            # ... over the filtered es the actor starts from
val_episodes: 16
val_every_episodes: 1024
state: robust                        # observed sum rate and own moves only, egocentric, no world frame
window: 4
action: disc
actor_base: es                       # action = filtered es move + learned correction
residual_scale: 1.0                  # es step x 0.5 .. x 2
residual_dither: false               # the step only: a learned dither shrink was myopic (docs/departures.md)
residual_penalty: 0.5                # stay near es where it does not pay to leave it
random_warmup: false
actor_init: random                   # (the residual's last layer starts at zero: it flies es_filtered)
feature: none
hidden: [128, 128]
twin_critic: true
target_noise: 0.2
target_noise_clip: 0.5
disc_penalty: 1.0
policy_delay: 2
target_update: soft
tau: 0.005
critic_warmup: 10000
gamma: 0.9
actor_lr: 1.0e-4
critic_lr: 1.0e-3
batch_size: 256
buffer_size: 1000000
learning_starts: 5000
updates_per_step: 2
num_envs: 32
exploration_noise: 0.15
exploration_noise_final: 0.03
noise_decay_episodes: 9000
reward_transform: log_diff
reward_scale: 10.0
grad_clip: 10.0
episodes: 12000
time_budget_min: 0
seed: 0
torch_threads: 1
