# PRIVILEGED. The opponent's action a_{-1,t}, chosen from its own observation o_{-1,t}.
# Keys match the OpponentObservation entries it was chosen for.

std_msgs/Header header
string arena
uint32[] copy
uint64[] episode
uint32[] step
uint32 action_dim           # number of discrete components per action
int32[] action              # len(copy) * action_dim indices, row-major
