# The controlled agent's action a_{1,t} for the observation entries it answers. Each entry echoes
# the (copy, episode, step) key of the AgentObservation entry it was chosen for.
# An action may have several discrete components (double speaker-listener: movement, message).

std_msgs/Header header      # stamp: when the agent node chose the actions
string arena                # arena namespace the observation came from
uint32[] copy
uint64[] episode
uint32[] step
uint32 action_dim           # number of discrete components per action
int32[] action              # len(copy) * action_dim indices, row-major
uint64 model_version        # ModelUpdate.version of the model that chose them (0: initial)
