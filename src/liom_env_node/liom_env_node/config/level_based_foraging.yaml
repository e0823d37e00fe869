# env_node parameters for level_based_foraging, as in the paper: 10 copies against all ten opponents.
# Use with: --ros-args -r __ns:=/arena_0 --params-file <this file>
/**:
  ros__parameters:
    environment: level_based_foraging
    copies: 10
    seed: 0
    opponent_ids: [-1]
    opponent_set: training  # held_out: opponents no training run meets
    action_timeout_s: 1.0
    episodes: 0
    publish_privileged: true
