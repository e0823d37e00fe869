import array
from collections.abc import Callable
from typing import Any

import numpy as np
import pytest
from tests.conftest import assert_batches_equal, make_keys

from liom_msgs.msg import AgentAction, AgentEmbedding, AgentObservation, ModelUpdate
from liom_msgs_py import (
    AgentObservationBatch,
    MessageError,
    ModelWeights,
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

CODECS: dict[str, tuple[Callable[[Any, int], Any], Callable[[Any], Any]]] = {
    'AgentObservation': (encode_agent_observation, decode_agent_observation),
    'AgentAction': (encode_agent_action, decode_agent_action),
    'AgentEmbedding': (encode_agent_embedding, decode_agent_embedding),
    'OpponentObservation': (encode_opponent_observation, decode_opponent_observation),
    'OpponentAction': (encode_opponent_action, decode_opponent_action),
    'OpponentEpisode': (encode_opponent_episode, decode_opponent_episode),
    'ModelUpdate': (encode_model_update, decode_model_update),
}


@pytest.mark.parametrize('name', sorted(CODECS))
def test_encode_decode_round_trip(samples, name):
    encode, decode = CODECS[name]
    msg = encode(samples[name], 1_700_000_000_123_456_789)
    assert type(msg).__name__ == name
    assert (msg.header.stamp.sec, msg.header.stamp.nanosec) == (1_700_000_000, 123_456_789)
    assert_batches_equal(decode(msg), samples[name])


def _observation_msg(samples):
    return encode_agent_observation(samples['AgentObservation'], 0)


def test_decode_rejects_observation_size_mismatch(samples):
    msg = _observation_msg(samples)
    msg.observation = msg.observation[:-1]
    with pytest.raises(
        MessageError, match=r'AgentObservation\.observation has 38 values, expected 3 rows x 13'
    ):
        decode_agent_observation(msg)


def test_decode_rejects_wrong_declared_dim(samples):
    msg = _observation_msg(samples)
    msg.observation_dim = 12
    with pytest.raises(MessageError, match=r'expected 3 rows x 12 = 36'):
        decode_agent_observation(msg)


@pytest.mark.parametrize('field', ['observation', 'reward'])
def test_decode_rejects_nan(samples, field):
    msg = _observation_msg(samples)
    values = getattr(msg, field)
    values[1] = float('nan')
    setattr(msg, field, values)
    with pytest.raises(MessageError, match=rf'AgentObservation\.{field} contains NaN or infinite values'):
        decode_agent_observation(msg)


@pytest.mark.parametrize('field', ['episode', 'step', 'reward', 'terminated'])
def test_decode_rejects_misaligned_arrays(samples, field):
    msg = _observation_msg(samples)
    setattr(msg, field, getattr(msg, field)[:2])
    with pytest.raises(MessageError, match=rf'AgentObservation\.{field} has 2 values, expected 3'):
        decode_agent_observation(msg)


def test_decode_rejects_repeated_copy(samples):
    msg = _observation_msg(samples)
    msg.copy = array.array('I', [0, 1, 1])
    with pytest.raises(MessageError, match=r'AgentObservation\.copy repeats \[1\]'):
        decode_agent_observation(msg)


def test_decode_rejects_negative_action(samples):
    msg = encode_agent_action(samples['AgentAction'], 0)
    msg.action[3] = -1
    with pytest.raises(MessageError, match=r'AgentAction\.action has negative action indices \(rows \[1\]\)'):
        decode_agent_action(msg)


def test_decode_rejects_embedding_width_mismatch(samples):
    msg = encode_agent_embedding(samples['AgentEmbedding'], 0)
    msg.log_var = msg.log_var[:30]
    with pytest.raises(MessageError, match=r'AgentEmbedding\.log_var has 30 values, expected 3 rows x 15'):
        decode_agent_embedding(msg)


def test_batch_rejects_nan_before_publishing():
    with pytest.raises(MessageError, match=r'AgentObservation\.observation contains NaN'):
        AgentObservationBatch(
            arena='',
            keys=make_keys(2),
            observation=np.array([[0.0], [np.nan]], np.float32),
            reward=np.zeros(2, np.float32),
            terminated=np.zeros(2, bool),
            truncated=np.zeros(2, bool),
        )


def test_batch_rejects_row_count_mismatch():
    with pytest.raises(
        MessageError, match=r'AgentObservation\.observation has shape \(3, 4\), expected \(2, dim\)'
    ):
        AgentObservationBatch(
            arena='',
            keys=make_keys(2),
            observation=np.zeros((3, 4), np.float32),
            reward=np.zeros(2, np.float32),
            terminated=np.zeros(2, bool),
            truncated=np.zeros(2, bool),
        )


def test_empty_messages_decode_to_empty_batches():
    for msg_type, decode in (
        (AgentObservation, decode_agent_observation),
        (AgentAction, decode_agent_action),
        (AgentEmbedding, decode_agent_embedding),
    ):
        assert len(decode(msg_type())) == 0


def _model_msg(samples) -> ModelUpdate:
    return encode_model_update(samples['ModelUpdate'], 0)


def test_model_update_checksum_mismatch_is_rejected(samples):
    msg = _model_msg(samples)
    msg.tensors[1].data[0] += 1.0
    with pytest.raises(MessageError, match=r'ModelUpdate\.checksum is .* the tensors hash to'):
        decode_model_update(msg)


def test_model_update_truncated_tensor_is_rejected(samples):
    msg = _model_msg(samples)
    msg.tensors[0].data = msg.tensors[0].data[:-3]
    with pytest.raises(MessageError, match=r"tensors\['encoder\.lstm\.weight_ih'\]\.data has 9725 values"):
        decode_model_update(msg)


def test_model_update_repeated_name_is_rejected(samples):
    msg = _model_msg(samples)
    msg.tensors = [msg.tensors[1], msg.tensors[1]]
    with pytest.raises(MessageError, match=r"tensors\['policy\.bias'\] appears twice"):
        decode_model_update(msg)


@pytest.mark.parametrize(
    ('text', 'problem'), [('{', 'is not valid JSON'), ('[1, 2]', 'must be a JSON object')]
)
def test_model_update_bad_config_is_rejected(samples, text, problem):
    msg = _model_msg(samples)
    msg.config_json = text
    with pytest.raises(MessageError, match=rf'ModelUpdate\.config_json {problem}'):
        decode_model_update(msg)


def test_model_weights_reject_nan():
    with pytest.raises(MessageError, match=r"ModelUpdate\.tensors\['w'\] contains NaN"):
        ModelWeights(1, 'e', 'liom', {}, {'w': np.array([1.0, np.nan], np.float32)})


def test_model_update_with_counts_for_other_arenas_than_named_is_rejected(samples):
    msg = _model_msg(samples)
    msg.learned_arenas = ['/arena_0']  # two counts
    with pytest.raises(MessageError, match='ModelUpdate has 1 learned_arenas but 2 learned_chunks'):
        decode_model_update(msg)
