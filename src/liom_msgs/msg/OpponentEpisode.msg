# PRIVILEGED. Which opponent policy plays each listed episode; published when the episodes start.
# For evaluation and analysis only (the method never trains on the identity).

std_msgs/Header header
string arena
uint32[] copy
uint64[] episode
string opponent_set         # registry name of the opponent set, e.g. "speaker_listener"
uint32[] opponent_id        # id within the set, 0..9
