# The controlled agent's local view for one lockstep tick of one arena: o_{1,t} together with
# r_{1,t-1} and the done flags of the transition that produced it. One entry per environment copy
# the env node hosts (parallel arrays, as in sensor_msgs/JointState).
#
# Entry i is identified by (arena, copy[i], episode[i], step[i]); an action answers it by echoing
# that key. step is t within the episode and starts at 0 after a reset, where the reward is 0 and
# both flags are false. When terminated[i] or truncated[i] is set, observation row i is the final
# observation of episode[i] and no action is expected for it.

std_msgs/Header header      # stamp: when the env node produced the tick
string arena                # arena namespace of the publishing env node, e.g. "/arena_0"
uint32[] copy               # environment copy index inside the arena, unique within a message
uint64[] episode            # episode counter of that copy, increasing
uint32[] step               # t within the episode
uint32 observation_dim      # length of one observation row
float32[] observation       # len(copy) * observation_dim values, row-major
float32[] reward            # r_{1,t-1} per copy
bool[] terminated           # the episode ended in a terminal state
bool[] truncated            # the episode was cut (time limit or lockstep timeout)
