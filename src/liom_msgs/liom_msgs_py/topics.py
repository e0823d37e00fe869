"""Topic names and the QoS chosen for each, shared by every publisher and subscriber.

Names are relative, so each env node's namespace (its arena) prefixes them; the model topic is
absolute because one trainer serves every arena. The local topics live under ``agent/`` and the
privileged ones under ``opponent/``, which is what makes the agent node's isolation checkable from
the ROS graph.
"""

from __future__ import annotations

from rclpy.qos import (
    DurabilityPolicy,
    HistoryPolicy,
    QoSProfile,
    ReliabilityPolicy,
)

__all__ = [
    'AGENT_ACTION',
    'AGENT_EMBEDDING',
    'AGENT_OBSERVATION',
    'ANSWER_HISTORY',
    'ARENA_MARKERS',
    'ARENA_SPEC',
    'EMBEDDING_MARKERS',
    'LOCAL_TOPICS',
    'MODEL',
    'MODEL_HISTORY',
    'OPPONENT_ACTION',
    'OPPONENT_EPISODE',
    'OPPONENT_OBSERVATION',
    'PRIVILEGED_TOPICS',
    'answer_qos',
    'live_qos',
    'model_qos',
    'spec_qos',
    'stream_qos',
    'view_qos',
]

AGENT_OBSERVATION = 'agent/observation'
AGENT_ACTION = 'agent/action'
AGENT_EMBEDDING = 'agent/embedding'
OPPONENT_OBSERVATION = 'opponent/observation'
OPPONENT_ACTION = 'opponent/action'
OPPONENT_EPISODE = 'opponent/episode'
ARENA_SPEC = 'env/spec'
ARENA_MARKERS = 'markers'
EMBEDDING_MARKERS = 'embedding_markers'
MODEL = '/liom/model'

LOCAL_TOPICS = (AGENT_OBSERVATION, AGENT_ACTION, AGENT_EMBEDDING)
PRIVILEGED_TOPICS = (OPPONENT_OBSERVATION, OPPONENT_ACTION, OPPONENT_EPISODE)
# The views (visualization_msgs/MarkerArray, for people) show privileged state too: the listener's
# goal, the opponent's identity. Neither is under agent/, and no agent subscribes to them.


def stream_qos() -> QoSProfile:
    """QoS of every per-tick topic (local and privileged) for its publisher and complete consumers.

    Complete consumers need every tick: the trainer and the recorder. Reliable with a deep
    history on both sides, since a writer with a short history drops samples a busy reader has
    not acknowledged yet; lockstep keeps a single tick in flight per arena, so the depth adds no
    latency. Transient-local for the reason given at :func:`answer_qos`: the env node starts once
    its writers have matched the readers it waits for, but the readers' side of that match may
    complete after the first tick went out (a recorder missed the first tick's opponent messages
    that way); the writer's history still delivers it. The agent reads with :func:`live_qos`.
    """
    return QoSProfile(
        history=HistoryPolicy.KEEP_LAST,
        depth=1000,
        reliability=ReliabilityPolicy.RELIABLE,
        durability=DurabilityPolicy.TRANSIENT_LOCAL,
    )


def live_qos() -> QoSProfile:
    """QoS of the agent node's ``agent/observation`` reader: reliable, transient-local, depth 2.

    Lockstep keeps at most two messages in flight to the agent (the final observations of
    episodes that ended, then the tick that waits for answers), so a history of two is all it
    needs, and a joining or restarted agent gets at most the last two messages written, never a
    backlog of old ticks. Transient-local because the env node sends its first tick once its
    writer has matched the agent's reader, while the reader's side of that match may complete
    later: a volatile reader then never received the first tick, and the env waited for its
    answer forever (seen once in a CI run on a loaded machine). An answer to an old tick is
    dropped by the env as stale, and tells it that the agent lives.
    """
    return QoSProfile(
        history=HistoryPolicy.KEEP_LAST,
        depth=2,
        reliability=ReliabilityPolicy.RELIABLE,
        durability=DurabilityPolicy.TRANSIENT_LOCAL,
    )


ANSWER_HISTORY = 1000


def answer_qos(depth: int = ANSWER_HISTORY) -> QoSProfile:
    """QoS of agent/action and agent/embedding for their publisher and for complete consumers.

    Complete consumers are those that need every answer (trainer, recorder). Transient-local:
    discovery is asymmetric, and a trainer's reader may be matched by the agent's writer only
    after the first answers went out; the writer's history then still delivers them. The env node
    subscribes with a depth of 10, the same asymmetry covering its own first action; a restarted
    env gets at most 10 old answers, which it drops as stale.
    """
    return QoSProfile(
        history=HistoryPolicy.KEEP_LAST,
        depth=depth,
        reliability=ReliabilityPolicy.RELIABLE,
        durability=DurabilityPolicy.TRANSIENT_LOCAL,
    )


MODEL_HISTORY = 8
"""Model updates the model topic keeps (see :func:`model_qos`)."""


def model_qos() -> QoSProfile:
    """QoS of /liom/model: reliable, transient-local, so a late-joining agent gets the latest models.

    Keep-last :data:`MODEL_HISTORY`, not 1: at depth 1 an update (several hundred KB, hundreds of
    DDS fragments) still being repaired over a slow or lossy link is replaced by the next one, and
    with two arenas producing updates an agent behind such a link may never receive a whole one.
    An agent applies the ones it gets in order; one that joins late gets the last few, of which
    the newest wins.
    """
    return QoSProfile(
        history=HistoryPolicy.KEEP_LAST,
        depth=MODEL_HISTORY,
        reliability=ReliabilityPolicy.RELIABLE,
        durability=DurabilityPolicy.TRANSIENT_LOCAL,
    )


def spec_qos() -> QoSProfile:
    """QoS of env/spec: transient-local, so every node that joins the arena gets its spec.

    Each env node publishes once. The depth is for the readers: a reader's history is shared by
    all writers of the topic (ROS messages have no DDS key), so at depth 1 an env node that reads
    its own spec after a rival's would lose the rival's (it did, in 3 of 3 test runs).
    """
    return QoSProfile(
        history=HistoryPolicy.KEEP_LAST,
        depth=16,
        reliability=ReliabilityPolicy.RELIABLE,
        durability=DurabilityPolicy.TRANSIENT_LOCAL,
    )


def view_qos() -> QoSProfile:
    """QoS of the views (``markers``, ``embedding_markers``): reliable, volatile, keep last 1.

    A view shows the latest state, and a frame a viewer missed is superseded by the next one, so
    the writer keeps only the last: a slow viewer never holds a backlog in the publisher. Reliable
    because RViz's marker displays subscribe reliable by default and a reliable reader does not
    match a best-effort writer (a best-effort reader does match a reliable writer). Volatile: a
    viewer that joins late waits one period for the next frame rather than getting an old one.
    """
    return QoSProfile(
        history=HistoryPolicy.KEEP_LAST,
        depth=1,
        reliability=ReliabilityPolicy.RELIABLE,
        durability=DurabilityPolicy.VOLATILE,
    )
