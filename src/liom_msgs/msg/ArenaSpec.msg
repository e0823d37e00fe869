# What an arena runs, announced once by its env node (transient-local, so every node that joins
# later receives it). The agent and the trainer check their model against it and stop with a
# message naming both sides if it does not fit; a second env node in the same arena stops too.

std_msgs/Header header          # stamp: when the env node started (the earlier env keeps the arena)
string arena
string env_id                   # unique per env node process
string environment              # the environment's name, as checkpoints record it
uint32 copies
uint32 observation_dim          # the controlled agent's observation width
uint32[] action_sizes           # sizes of its action components
uint32 opponent_observation_dim
uint32[] opponent_action_sizes
