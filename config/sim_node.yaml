# sim_node parameters (ros__parameters format; msg_docs/nodes.md explains each one).
# Use: sim_node --ros-args --params-file config/sim_node.yaml
# /**/sim_node: sim_node in any namespace (-r __ns:=/uav2 reads this file too)
/**/sim_node:
  ros__parameters:
    scenario: heterogeneous   # built-in name or a scenario YAML/JSON file
    seed: 0                   # seed of the user draws (as uav-rl eval --seed)
    episodes: 0               # 0 = run forever (users drawn in blocks of 100)
    clock: lockstep           # lockstep (a slot per move) or realtime (a slot per tick)
    slot_rate: 10.0           # Hz; a cap in lockstep (0 = as fast as moves come)
    retransmit_s: 0.5         # lockstep: re-publish the waiting /uav/rss after this long
    start_delay_s: 0.2        # lockstep: from the policy matching to slot 0 (other readers)
    frame_id: map             # frame of /uav/pose, /uav/path and /users/markers
    exit_when_done: false     # exit once `episodes` episodes are flown
