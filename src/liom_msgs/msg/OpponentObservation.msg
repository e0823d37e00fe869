# PRIVILEGED. The opponent's observation o_{-1,t}, a reconstruction target of the decoder.
# Published in the arena's opponent/ namespace, for the trainer and the recorder only: the agent node
# never subscribes to it. Keys match the AgentObservation entries of the same tick.

std_msgs/Header header
string arena
uint32[] copy
uint64[] episode
uint32[] step
uint32 observation_dim
float32[] observation       # len(copy) * observation_dim values, row-major
