# Paper Fig. 5: heterogeneous users relocate to [80,100]^2 at slot 40 (two-stage mobile tracking).
name: two-stage
area: [[0, 100], [0, 100]]
start: [10, 10]
horizon: 75
window: 3
altitude: 30
max_step: 2
path_loss_exponent: 2
ref_gain_db: 0
noise_power_db: 0
bounds: true
users: {count: 15, region: [[70, 90], [30, 50]], powers: 1.0}
mobility: {model: two_stage, switch_slot: 40, region: [[80, 100], [80, 100]]}
channel: {shadowing_std_db: 0, fading: none, rss_noise_std_db: 0}
