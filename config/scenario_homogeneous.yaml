# Paper Fig. 3: users uniform in [80,100]^2, the training distribution of the paper.
name: homogeneous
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
users: {count: 15, region: [[80, 100], [80, 100]], powers: 1.0}
mobility: {model: static}
channel: {shadowing_std_db: 0, fading: none, rss_noise_std_db: 0}
