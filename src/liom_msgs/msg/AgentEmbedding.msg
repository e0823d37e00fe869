# The opponent embedding the agent node computed from local information only: mean and log-variance
# of q(z_t | o_{1,1:t}, a_{1,1:t-1}, r_{1,1:t-1}) for each answered observation entry.

std_msgs/Header header
string arena
uint32[] copy
uint64[] episode
uint32[] step
uint32 latent_dim
float32[] mean              # len(copy) * latent_dim values, row-major
float32[] log_var           # len(copy) * latent_dim values, row-major
uint64 model_version
