"""The Python side of liom_msgs: typed NumPy batches, validated conversion, topics, QoS, run loop.

Every node converts messages through this package, so a malformed message is rejected the same
way everywhere: with a :class:`MessageError` that names the message, the field and the problem.
"""

from liom_msgs_py.batches import (
    AgentActionBatch,
    AgentEmbeddingBatch,
    AgentObservationBatch,
    ModelWeights,
    OpponentActionBatch,
    OpponentEpisodeBatch,
    OpponentObservationBatch,
    StepKeys,
)
from liom_msgs_py.checksum import model_checksum
from liom_msgs_py.codec import (
    decode_agent_action,
    decode_agent_embedding,
    decode_agent_observation,
    decode_model_update,
    decode_opponent_action,
    decode_opponent_episode,
    decode_opponent_observation,
    encode_agent_action,
    encode_agent_embedding,
    encode_agent_observation,
    encode_model_update,
    encode_opponent_action,
    encode_opponent_episode,
    encode_opponent_observation,
)
from liom_msgs_py.errors import MessageError
from liom_msgs_py.parameters import declare_number
from liom_msgs_py.spinning import run_node, spin_until_stopped, wait_for_acknowledgements
from liom_msgs_py.validation import (
    require_finite,
    require_length,
    require_rows,
    require_unique,
)

__all__ = [
    'AgentActionBatch',
    'AgentEmbeddingBatch',
    'AgentObservationBatch',
    'MessageError',
    'ModelWeights',
    'OpponentActionBatch',
    'OpponentEpisodeBatch',
    'OpponentObservationBatch',
    'StepKeys',
    'declare_number',
    'decode_agent_action',
    'decode_agent_embedding',
    'decode_agent_observation',
    'decode_model_update',
    'decode_opponent_action',
    'decode_opponent_episode',
    'decode_opponent_observation',
    'encode_agent_action',
    'encode_agent_embedding',
    'encode_agent_observation',
    'encode_model_update',
    'encode_opponent_action',
    'encode_opponent_episode',
    'encode_opponent_observation',
    'model_checksum',
    'require_finite',
    'require_length',
    'require_rows',
    'require_unique',
    'run_node',
    'spin_until_stopped',
    'wait_for_acknowledgements',
]
