# Paper Fig. 4: users uniform in [70,90]x[30,50], a region never used for the paper's training.
name: heterogeneous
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
mobility: {model: static}
channel: {shadowing_std_db: 0, fading: none, rss_noise_std_db: 0}
