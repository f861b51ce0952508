# policy_node parameters (ros__parameters format; msg_docs/nodes.md explains each one).
# Use: policy_node --ros-args --params-file config/policy_node.yaml
# /**/policy_node: policy_node in any namespace (-r __ns:=/uav2 reads this file too)
/**/policy_node:
  ros__parameters:
    policy: dpg               # dpg (learned), es or es_filtered (extremum seeking), hover, random
    checkpoint: ''            # dpg checkpoint file; '' = the policy shipped with the package
    exploration_noise: 0.0    # Gaussian std in the normalised action space (data collection)
    seed: 0                   # seed of the policy's own randomness (noise, random moves)
    max_step: 2.0             # V, metres per slot (the episode start event overrides it)
    start: [10.0, 10.0]       # q_0, metres: where the UAV takes off
    area: [0.0, 100.0, 0.0, 100.0]   # [xmin, xmax, ymin, ymax] the UAV may fly in, metres
    altitude: 0.0             # the UAV's, metres, for the step gain; 0 = not told
    horizon: 75               # T, slots per episode (the episode start event overrides it)
