# trainer_node parameters (ros__parameters format; msg_docs/nodes.md explains each one).
# Use: trainer_node --ros-args --params-file config/trainer_node.yaml
# /**/trainer_node: trainer_node in any namespace (-r __ns:=/uav2 reads this file too)
/**/trainer_node:
  ros__parameters:
    config: ''                # TrainConfig YAML; '' = the package's config/train_default.yaml
    out_dir: runs/trainer_node   # checkpoint.safetensors, policy.safetensors go here
    checkpoint_every_s: 60.0  # write a checkpoint this often (and at exit)
    logs_dir: ''              # MCAP tracking runs to pre-fill the replay buffer from
    resume: true              # continue from out_dir/checkpoint.safetensors if present
    flying_policy: dpg        # announce only policies that validate no worse than this
