# Execution-time model (encoder + policy) published by a trainer on the transient-local model topic,
# so that an agent node that joins late receives the latest one.
#
# checksum is the SHA-256 (lowercase hex) of, for each tensor in order: the UTF-8 name, a NUL byte,
# the shape as little-endian uint32 values, then the data as little-endian float32 values.
# liom_msgs_py.model_checksum computes it.

std_msgs/Header header
uint64 version              # increases with every update of one training run, starts at 1
string environment          # environment the model was trained on, e.g. "speaker_listener"
string method               # "liom", "nom", ...
string config_json          # the execution configuration (sizes) as a JSON object
liom_msgs/Tensor[] tensors
string checksum
string[] trained_arenas      # the arena of every chunk learned from since the previous update, in order
uint32 rollout_length        # steps per copy in each of those chunks (ticks of its arena learned from)
string[] learned_arenas      # every arena learned from since the trainer started ...
uint64[] learned_chunks      # ... and the chunks of it learned from in all: an agent that missed an
                             # update (keep-last 1 replaces it) still knows what was learned
