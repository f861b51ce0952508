# The default shipped before the robust one (pooled_best state, trained on anywhere + spread); kept to reproduce docs/research_notes.md.
name: pooled-best
train_scenarios: [anywhere, spread]  # 20 m clusters anywhere, and users all over the area
relocate_prob: 0.3                   # 30% of the batches see the users jump mid-episode
val_scenario: [homogeneous, heterogeneous, anywhere]   # one fixed set of 32 episodes each
val_select: margin_es                # keep the policy whose worst margin over es is best
val_episodes: 32
val_every_episodes: 1024             # model selection: policy.safetensors is the best validation
state: pooled_best                   # K-invariant egocentric RSS differences (dB), own moves, memory of the peak
window: 4
action: disc                         # point in the unit disc, no 0/2pi seam
random_warmup: false                 # zero-padded window instead of L random moves
actor_init: forward                  # the initial policy climbs the fitted RSS gradient
feature: none
hidden: [128, 128]
twin_critic: true                    # TD3: clipped double-Q, target smoothing, delayed actor
target_noise: 0.2
target_noise_clip: 0.5
disc_penalty: 1.0                    # keep the actor out of the full-step dead zone so it can learn to slow down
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
updates_per_step: 4
num_envs: 32
exploration_noise: 0.15
exploration_noise_final: 0.03
noise_decay_episodes: 12000
reward_transform: log_diff            # learn on log R_{t+1} - log R_t (potential-based shaping)
reward_scale: 10.0
grad_clip: 10.0
episodes: 16000
time_budget_min: 0
seed: 0
torch_threads: 1
