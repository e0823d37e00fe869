"""Training the RL opponents of double speaker-listener and level-based foraging (paper Appendix C).

The paper trains them in pairs with MADDPG; any sound method will do, and this one reuses the
project's A2C: each agent of a pair is an independent NOM learner (actor-critic on its own
observation, the same :class:`~liom_trainer.learner.Learner` and update as ``liom train``), and
the two play each other, one in the controlled seat and one in the opponent seat. Each network
reads the observation in the opponent's layout (the controlled seat's observation reduced by the
spec's ``opponent_layout``), so both members of a pair can be deployed as opponents.

* Double speaker-listener: members 2k and 2k+1 form pair k (k = 0..4). Each speaks with its
  fixed colour->message map k; only its movement is learned, from its partner's messages. The
  reward is shared.
* Level-based foraging: members 4+2k and 5+2k form pair k (k = 0..2); the whole action is learned,
  each agent from its own share of the loaded food. Stochastic at run time: actions are sampled
  from the softmax (the paper got stochasticity from dropout).

The held-out opponent set (``opponent_set='held_out'``), which no LIOM run trains with, is trained
the same way: the five navigating pairs speak with the held-out maps, the three foraging pairs
are ids 2..7 after the held-out heuristics H5 and H6, and every pair's seeds come from
``(seed, pair, 1)``, so its policies are new ones.

Everything random derives from ``(seed, pair)``: rerunning the command gives the same weights.
The exported policy is the actor without its value head, in the env node's weights format
(:mod:`liom_env_node.trained_policies`), taken at the pair's best evaluation (``keep``).
"""

from __future__ import annotations

import argparse
import csv
import dataclasses
import shutil
import subprocess
import time
from collections.abc import Callable
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass, field
from multiprocessing import get_context
from pathlib import Path
from typing import Any, cast

import numpy as np
import torch
from numpy.typing import NDArray
from torch import nn

from liom_agent_node.agent_model import AgentModel, AgentModelConfig
from liom_agent_node.inference import ActingOutput, NumpyActing
from liom_env_node.environments import (
    FORAGING_FULL_SIGHT_HELD_OUT_POLICY_WEIGHTS,
    FORAGING_FULL_SIGHT_POLICY_WEIGHTS,
    FORAGING_HELD_OUT_POLICY_WEIGHTS,
    FORAGING_POLICY_WEIGHTS,
    FORAGING_VARIANTS,
    OPPONENT_SETS,
    EnvironmentSpec,
    builtin_environment,
)
from liom_env_node.message_maps import (
    HELD_OUT_NAVIGATOR_WEIGHTS,
    NAVIGATOR_WEIGHTS,
    OPPONENT_COLOUR,
    MessageMaps,
    RandomNavigation,
    SpeakingNavigators,
    speaker_maps,
)
from liom_env_node.opponents import OpponentFamily, OpponentPolicy
from liom_env_node.pairs import PairResult, UniformRandomPolicy, play_pair
from liom_env_node.trained_policies import (
    PolicyWeights,
    TrainedPolicies,
    load_policy_weights,
    save_policy_weights,
    shipped_weights,
)
from liom_env_node.vector import BatchObservation, BatchStep
from liom_msgs_py.actions import sample_actions
from liom_trainer.config import TrainConfig
from liom_trainer.gradients import record_acting
from liom_trainer.learner import Chunk, Learner
from liom_trainer.run_lock import RunDirectoryLock
from liom_trainer.statistics import confidence_interval
from liom_trainer.time_major import stack_steps

__all__ = [
    'HELD_OUT_PAIR_PLANS',
    'PAIR_PLANS',
    'OpponentTrainingConfig',
    'PairPlan',
    'deployed_family',
    'export_policies',
    'pair_baselines',
    'pair_plan',
    'team_return',
    'train_opponents',
    'train_pair',
]

Array = NDArray[np.float32]

LOG_COLUMNS = ('step', 'team_return_mean', 'team_return_ci95', 'wall_time_s')
"""Columns of a pair's training log (evaluations of the deployed form, in both seats)."""

KEEP_CHOICES = ('best', 'last')
"""Which of a pair's evaluated weights it ships. The authors' code ships each MADDPG foraging
policy from its best saved step (`lb_foraging/pretrained_output.py`): a pair's training can
collapse late (full-sight foraging pairs 1 and 2 fell from team returns 0.60 and 0.59 to 0.17
and 0.26 by their last evaluation), and its last weights are then a partner that barely forages."""


def _option(default: Any, help_text: str) -> Any:
    return field(default=default, metadata={'help': help_text})


@dataclass(frozen=True)
class OpponentTrainingConfig:
    """Everything that decides the training of one environment's RL opponents."""

    env: str = _option('double_speaker_listener', 'double_speaker_listener or level_based_foraging')
    seed: int = _option(0, 'base seed; pair k trains from the seed sequence (seed, k)')
    total_steps: int = _option(2_000_000, 'environment steps per pair, summed over the copies')
    num_envs: int = _option(10, 'parallel environment copies')
    rollout_length: int = _option(5, 'steps per copy between updates')
    hidden_size: int = _option(64, 'width of the two hidden layers (the paper searched 64 to 128)')
    a2c_learning_rate: float = _option(3e-4, 'Adam learning rate of each actor-critic')
    entropy_coef: float = _option(1e-3, 'entropy bonus beta of each actor-critic')
    reward_scale: float = _option(1.0, 'the A2C loss sees rewards times this')
    gamma: float = _option(0.99, 'discount factor')
    preset: str = _option('paper', "liom train preset of each agent's other A2C settings")
    bootstrap_truncated: bool = _option(True, 'bootstrap time limits from V(last observation)')
    eval_every_steps: int = _option(200_000, 'evaluate the deployed form after every this many steps')
    eval_episodes: int = _option(200, 'episodes per evaluation')
    keep: str = _option(
        'best',
        "the weights a pair ships: 'best' (of its evaluations, the highest team return) or 'last'",
    )
    opponent_set: str = _option(
        'training', 'the set trained: training, or held_out (its own maps and seeds; no LIOM run meets it)'
    )

    def __post_init__(self) -> None:
        if self.env not in PAIR_PLANS:
            msg = f'env must be one of {", ".join(PAIR_PLANS)}, got {self.env!r}'
            raise ValueError(msg)
        if self.opponent_set not in OPPONENT_SETS:
            msg = f'opponent_set must be one of {", ".join(OPPONENT_SETS)}, got {self.opponent_set!r}'
            raise ValueError(msg)
        if self.keep not in KEEP_CHOICES:
            msg = f'keep must be one of {", ".join(KEEP_CHOICES)}, got {self.keep!r}'
            raise ValueError(msg)
        for name in (
            'total_steps',
            'num_envs',
            'rollout_length',
            'hidden_size',
            'eval_every_steps',
            'eval_episodes',
        ):
            if getattr(self, name) < 1:
                msg = f'{name} must be at least 1, got {getattr(self, name)}'
                raise ValueError(msg)

    @classmethod
    def recommended(cls, env: str, **changes: Any) -> OpponentTrainingConfig:
        """The settings the shipped weights of ``env`` were trained with, with ``changes`` applied.

        Raises:
            ValueError: ``env`` has no RL-trained opponents, or a change has a bad value.
        """
        if env not in PAIR_PLANS:
            msg = f'env must be one of {", ".join(PAIR_PLANS)}, got {env!r}'
            raise ValueError(msg)
        return cls(**{'env': env, **RECOMMENDED[env], **changes})

    def learner_config(self, seed: int) -> TrainConfig:
        """The A2C settings of one agent: NOM from :attr:`preset` with these fields' values."""
        return TrainConfig.from_preset(
            self.preset,
            env=self.env,
            method='nom',
            seed=seed,
            num_envs=self.num_envs,
            rollout_length=self.rollout_length,
            hidden_size=self.hidden_size,
            a2c_learning_rate=self.a2c_learning_rate,
            entropy_coef=self.entropy_coef,
            reward_scale=self.reward_scale,
            gamma=self.gamma,
            bootstrap_truncated=self.bootstrap_truncated,
        )

    def to_json(self) -> dict[str, Any]:
        """JSON form, kept in the weights file's provenance."""
        return dataclasses.asdict(self)

    @property
    def held_out(self) -> bool:
        """Whether this trains the held-out set's members."""
        return self.opponent_set == 'held_out'

    @property
    def plan(self) -> PairPlan:
        """The pairs of the set trained."""
        return pair_plan(self.env, self.opponent_set)

    @property
    def weights_file(self) -> str:
        """The shipped weights file of the set trained."""
        return (HELD_OUT_WEIGHT_FILES if self.held_out else WEIGHT_FILES)[self.env]


def config_help(name: str) -> str:
    """The one-line description of an :class:`OpponentTrainingConfig` field."""
    return str(next(f.metadata['help'] for f in dataclasses.fields(OpponentTrainingConfig) if f.name == name))


@dataclass(frozen=True)
class PairPlan:
    """Which members of an environment's opponent set are RL-trained, and what they learn."""

    pairs: tuple[tuple[int, int], ...]
    """Opponent ids of each pair; the first plays the controlled seat in training."""
    learned_sizes: tuple[int, ...]
    """Action components the network chooses."""
    speaks: bool
    """The agent adds its message-map message to the learned movement (double speaker-listener)."""

    @property
    def members(self) -> tuple[int, ...]:
        """Every trained opponent id, in weights-file order."""
        return tuple(member for pair in self.pairs for member in pair)


_FORAGING_PAIRS = PairPlan(tuple((4 + 2 * k, 5 + 2 * k) for k in range(3)), (6,), speaks=False)

PAIR_PLANS = {
    'double_speaker_listener': PairPlan(tuple((2 * k, 2 * k + 1) for k in range(5)), (5,), speaks=True),
    'level_based_foraging': _FORAGING_PAIRS,
    'level_based_foraging_full_sight': _FORAGING_PAIRS,
}
"""The paper's pairs: five navigating pairs, three foraging pairs (at either sight)."""

_HELD_OUT_FORAGING_PAIRS = PairPlan(tuple((2 + 2 * k, 3 + 2 * k) for k in range(3)), (6,), speaks=False)
HELD_OUT_PAIR_PLANS = {
    'double_speaker_listener': PAIR_PLANS['double_speaker_listener'],
    'level_based_foraging': _HELD_OUT_FORAGING_PAIRS,
    'level_based_foraging_full_sight': _HELD_OUT_FORAGING_PAIRS,
}
"""The held-out set's pairs: five navigating pairs on the held-out maps; three foraging pairs, ids
2..7 after the held-out set's two heuristics."""


def pair_plan(env: str, opponent_set: str = 'training') -> PairPlan:
    """The pairs of ``env``'s RL-trained members in ``opponent_set`` (training or held_out)."""
    return (HELD_OUT_PAIR_PLANS if opponent_set == 'held_out' else PAIR_PLANS)[env]


RECOMMENDED: dict[str, dict[str, Any]] = {
    # Shared reward of -squared distance: with the paper's A2C settings one pair of five diverged
    # (team return -98, random play -39); the authors' normalised returns keep the critic's
    # scale. Entropy at the top of the paper's range keeps both navigators exploring until they
    # read each other's messages.
    'double_speaker_listener': {
        'total_steps': 3_000_000,
        'a2c_learning_rate': 3e-4,
        'entropy_coef': 0.01,
        'reward_scale': 1.0,
        'preset': 'authors',
        'bootstrap_truncated': False,
    },
    # Sparse food shares of at most 1 per episode: unscaled; 0.01 entropy kept it near uniform.
    'level_based_foraging': {
        'total_steps': 3_000_000,
        'a2c_learning_rate': 5e-4,
        'entropy_coef': 0.001,
        'reward_scale': 1.0,
    },
}
"""Per-environment settings of the shipped weights (short A2C searches, see the package README)."""
# The sight-4 settings, not searched again at full sight.
RECOMMENDED['level_based_foraging_full_sight'] = RECOMMENDED['level_based_foraging']

WEIGHT_FILES = {
    'double_speaker_listener': NAVIGATOR_WEIGHTS,
    'level_based_foraging': FORAGING_POLICY_WEIGHTS,
    'level_based_foraging_full_sight': FORAGING_FULL_SIGHT_POLICY_WEIGHTS,
}
"""The shipped weights file of each environment's trained members."""
HELD_OUT_WEIGHT_FILES = {
    'double_speaker_listener': HELD_OUT_NAVIGATOR_WEIGHTS,
    'level_based_foraging': FORAGING_HELD_OUT_POLICY_WEIGHTS,
    'level_based_foraging_full_sight': FORAGING_FULL_SIGHT_HELD_OUT_POLICY_WEIGHTS,
}
"""The same for the held-out set."""

_HELD_OUT_SEED_STREAM = 1
"""A held-out pair's seeds come from the seed sequence (seed, pair, 1): other weights than the
training set's pair of the same seed."""


class _Seat:
    """One learning agent of a pair: its learner, the acting forward pass and its sampling stream."""

    def __init__(
        self, learner: Learner, member: int, plan: PairPlan, rng: np.random.Generator, maps: NDArray[np.int64]
    ) -> None:
        self.learner = learner
        self.acting = NumpyActing(learner.model)
        self.member = member
        self.plan = plan
        self.rng = rng
        self.maps = MessageMaps(maps, OPPONENT_COLOUR) if plan.speaks else None

    def act(self, view: Array) -> tuple[NDArray[np.int64], NDArray[np.int64], ActingOutput]:
        """(learned action, environment action, traced forward pass) for every copy."""
        out = self.acting.step(None, view, None, trace=True)
        noise = self.rng.gumbel(size=out.logits.shape).astype(np.float32)
        learned = sample_actions(out.logits, noise, self.plan.learned_sizes)
        if self.maps is None:
            return learned, learned, out
        variant = np.full(view.shape[0], self.member, dtype=np.int64)
        return learned, np.stack([learned[:, 0], self.maps.messages(variant, view)], axis=1), out

    def value(self, view: Array) -> Array:
        """V of the given observations."""
        value: Array = self.acting.step(None, view, None).value
        return value


def _new_learner(config: OpponentTrainingConfig, spec: EnvironmentSpec, seed: int) -> Learner:
    train_config = config.learner_config(seed)
    spaces = spec.spaces()
    shapes = AgentModelConfig(
        environment=spec.name,
        method='nom',
        observation_dim=spaces.opponent_observation_dim,
        action_sizes=config.plan.learned_sizes,
        latent_dim=0,
        encoder_input_dim=0,
        hidden_size=config.hidden_size,
    )
    with torch.random.fork_rng():
        torch.manual_seed(seed)
        model = AgentModel(shapes)
    return Learner(model, None, train_config, torch.Generator().manual_seed(seed))


def _pair_seeds(seed: int, pair: int, held_out: bool = False) -> tuple[int, int, int, int]:
    """Seeds of (environment, seat 0 init and sampling, seat 1 init and sampling, evaluation)."""
    entropy = [seed, pair, _HELD_OUT_SEED_STREAM] if held_out else [seed, pair]
    a, b, c, d = np.random.SeedSequence(entropy).generate_state(4)
    return int(a), int(b), int(c), int(d)


def export_policies(learners: list[Learner], names: list[str], provenance: dict[str, Any]) -> PolicyWeights:
    """The learners' actors (hidden layers and logits, no value head) stacked as an env-node family."""
    per_member: list[list[tuple[Array, Array]]] = []
    for learner in learners:
        policy = learner.model.policy
        linears = [cast(nn.Linear, policy.trunk[0]), cast(nn.Linear, policy.trunk[2]), policy.head]
        arrays = [(linear.weight.detach().numpy(), linear.bias.detach().numpy()) for linear in linears]
        arrays[-1] = (arrays[-1][0][:-1], arrays[-1][1][:-1])  # drop the value row
        per_member.append([(np.ascontiguousarray(w.T, np.float32), b.astype(np.float32)) for w, b in arrays])
    layers = [
        (np.stack([member[k][0] for member in per_member]), np.stack([member[k][1] for member in per_member]))
        for k in range(len(per_member[0]))
    ]
    sizes = learners[0].model.config.action_sizes
    return PolicyWeights(tuple(names), tuple(layers), sizes, provenance)


def deployed_family(
    env: str, weights: PolicyWeights, members: tuple[int, ...], opponent_set: str = 'training'
) -> OpponentFamily:
    """Trained members as the opponent set plays them: variant v is opponent ``members[v]``.

    Where the members speak, variant v also sends the messages of map ``members[v]`` of
    ``opponent_set``'s maps.
    """
    family = TrainedPolicies(weights)
    if PAIR_PLANS[env].speaks:
        maps = speaker_maps(opponent_set)[list(members)]
        return SpeakingNavigators(MessageMaps(maps, OPPONENT_COLOUR), family)
    return family


def pair_baselines(env: str, members: tuple[int, ...], opponent_set: str = 'training') -> OpponentFamily:
    """The same members with random learned parts: random navigation with their messages, or random play."""
    if PAIR_PLANS[env].speaks:
        maps = speaker_maps(opponent_set)[list(members)]
        return SpeakingNavigators(MessageMaps(maps, OPPONENT_COLOUR), RandomNavigation())
    return _RandomFamily(PAIR_PLANS[env].learned_sizes)


class _RandomFamily(OpponentFamily):
    """Uniformly random actions for any member."""

    def __init__(self, sizes: tuple[int, ...]) -> None:
        self.policy = UniformRandomPolicy(sizes)

    def act_as(
        self, variant: NDArray[np.int64], observation: Array, state: Array, rng: np.random.Generator
    ) -> tuple[NDArray[np.int64], Array]:
        return self.policy.act(observation, state, rng)


def evaluate_pair(
    spec: EnvironmentSpec,
    controlled: OpponentPolicy,
    opponent: OpponentPolicy,
    episodes: int,
    seed: int,
) -> PairResult:
    """Both seat orders, ``episodes`` each: how the pair does whichever member takes which seat."""
    first = play_pair(spec, controlled, opponent, episodes, seed)
    second = play_pair(spec, opponent, controlled, episodes, seed + 1)
    return PairResult(np.concatenate([first.returns, second.returns[:, ::-1]]), first.observations)


def train_pair(
    config: OpponentTrainingConfig,
    pair: int,
    log_path: Path,
    report: Callable[[str], None] = print,
) -> PolicyWeights:
    """Train pair ``pair`` for ``config.total_steps`` steps; log evaluations to ``log_path`` (CSV).

    Returns the two members' exported policies (member order as in the pair), at the evaluation
    ``config.keep`` names (the first of equal best ones); their provenance names its step and team
    return (``kept_step``, ``kept_team_return``).
    """
    spec = builtin_environment(config.env)
    plan = config.plan
    if not 0 <= pair < len(plan.pairs):
        msg = f'{config.env} has pairs 0..{len(plan.pairs) - 1}, got {pair}'
        raise ValueError(msg)
    members = plan.pairs[pair]
    env_seed, seed_0, seed_1, eval_seed = _pair_seeds(config.seed, pair, config.held_out)
    maps = speaker_maps(config.opponent_set)
    seats = [
        _Seat(_new_learner(config, spec, seed), member, plan, np.random.default_rng([seed, 1]), maps)
        for seed, member in zip((seed_0, seed_1), members, strict=True)
    ]
    if spec.make_batched is None or spec.opponent_layout is None:
        msg = f'{config.env} has no batched implementation or opponent layout'
        raise ValueError(msg)
    layout = np.asarray(spec.opponent_layout, dtype=np.int64)
    env = spec.make_batched(config.num_envs, env_seed)
    current: BatchObservation | BatchStep = env.reset(env_seed)
    start = np.ones(config.num_envs, np.bool_)
    names = [_member_name(config, member) for member in members]
    provenance = {'pair': pair, 'members': list(members), 'config': config.to_json()}

    def views(observed: BatchObservation | BatchStep) -> tuple[Array, Array]:
        return observed.observation[:, layout], observed.opponent_observation

    shipped: PolicyWeights | None = None

    def evaluation(step: int, wall_time: float, writer: Any) -> None:
        nonlocal shipped
        weights = export_policies([s.learner for s in seats], names, provenance)
        family = deployed_family(config.env, weights, members, config.opponent_set)
        result = evaluate_pair(spec, family.member(0), family.member(1), config.eval_episodes, eval_seed)
        team = team_return(config.env, result)
        writer.writerow([step, f'{team.mean():.6g}', f'{confidence_interval(team):.6g}', f'{wall_time:.1f}'])
        ci95 = confidence_interval(team)
        report(f'{config.env} pair {pair}: step {step:,}, team return {team.mean():.3f} +- {ci95:.3f}')
        if config.keep == 'last' or shipped is None or team.mean() > shipped.provenance['kept_team_return']:
            kept = {'kept_step': step, 'kept_team_return': float(team.mean())}
            shipped = dataclasses.replace(weights, provenance={**provenance, **kept})

    log_path.parent.mkdir(parents=True, exist_ok=True)
    step, wall_time, next_evaluation = 0, 0.0, config.eval_every_steps
    with log_path.open('w', newline='') as stream:
        writer = csv.writer(stream)
        writer.writerow(LOG_COLUMNS)
        evaluation(0, 0.0, writer)
        started = time.perf_counter()
        while step < config.total_steps:
            observed: list[list[Array]] = [[], []]
            actions: list[list[NDArray[np.int64]]] = [[], []]
            rewards: list[list[Array]] = [[], []]
            truncation: list[list[Array]] = [[], []]
            outputs: list[list[ActingOutput]] = [[], []]
            starts: list[NDArray[np.bool_]] = []
            dones: list[NDArray[np.bool_]] = []
            truncated: list[NDArray[np.bool_]] = []
            revisions = [seat.learner.model.revision for seat in seats]
            for _ in range(config.rollout_length):
                seen = views(current)
                chosen = [seat.act(view) for seat, view in zip(seats, seen, strict=True)]
                result = env.step(chosen[0][1], chosen[1][1])
                final = (result.final_observation[:, layout], result.final_opponent_observation)
                bootstrapped = result.truncated & config.bootstrap_truncated
                for index, seat in enumerate(seats):
                    observed[index].append(seen[index])
                    actions[index].append(chosen[index][0])
                    outputs[index].append(chosen[index][2])
                    rewards[index].append(result.reward if index == 0 else result.opponent_reward)
                    value = np.zeros(config.num_envs, np.float32)
                    if bootstrapped.any():
                        value[bootstrapped] = seat.value(final[index][bootstrapped])
                    truncation[index].append(value)
                starts.append(start)
                dones.append(result.done)
                truncated.append(bootstrapped)
                start = result.done
                current = result
            seen = views(current)
            for index, seat in enumerate(seats):
                seat.learner.update(
                    Chunk(
                        encoder_input=None,
                        observation=torch.from_numpy(stack_steps([*observed[index], seen[index]])),
                        episode_start=torch.from_numpy(stack_steps([*starts, start])),
                        action=torch.from_numpy(stack_steps(actions[index])),
                        reward=torch.from_numpy(stack_steps(rewards[index])),
                        done=torch.from_numpy(stack_steps(dones)),
                        truncation_value=torch.from_numpy(stack_steps(truncation[index])),
                        truncated=torch.from_numpy(stack_steps(truncated)),
                        # NOM learns no opponent model: no targets.
                        opponent_observation=torch.zeros((config.rollout_length, config.num_envs, 0)),
                        opponent_action=torch.zeros(
                            (config.rollout_length, config.num_envs, 0), dtype=torch.int64
                        ),
                        initial_state=None,
                        acting=record_acting(outputs[index], revisions[index]),
                    )
                )
            step += config.rollout_length * config.num_envs
            if step >= next_evaluation or step >= config.total_steps:
                wall_time = time.perf_counter() - started
                evaluation(step, wall_time, writer)
                stream.flush()
                next_evaluation += config.eval_every_steps
    assert shipped is not None  # step 0 is always evaluated
    report(
        f'{config.env} pair {pair}: keeps the weights of step {shipped.provenance["kept_step"]:,}'
        f' ({config.keep}, team return {shipped.provenance["kept_team_return"]:.3f})'
    )
    return shipped


def _member_name(config: OpponentTrainingConfig, member: int) -> str:
    prefix = 'held-out-' if config.held_out else ''
    if config.plan.speaks:
        return f'{prefix}navigator-{member}'
    return f'{prefix}rl-{member - config.plan.members[0]}'


def team_return(env: str, result: PairResult) -> NDArray[np.float64]:
    """The pair's figure of merit: the shared return (speaker-listener) or the food both loaded (LBF)."""
    if PAIR_PLANS[env].speaks:
        shared: NDArray[np.float64] = result.returns[:, 1]
        return shared
    return result.team_return


def _train_job(config: OpponentTrainingConfig, pair: int, out: Path) -> str:
    """Train one pair in this process and save its weights; returns the weights path."""
    torch.set_num_threads(1)
    torch.set_flush_denormal(True)  # see training.configure_compute
    weights = train_pair(config, pair, out / f'pair{pair}.csv', report=lambda line: print(line, flush=True))
    path = out / f'pair{pair}.npz'
    save_policy_weights(path, weights)
    return str(path)


def _finished(path: Path, config: OpponentTrainingConfig) -> bool:
    """A pair's weights exist and were trained with this configuration."""
    if not path.exists():
        return False
    stored = load_policy_weights(path).provenance.get('config')
    # Weights trained before there were opponent sets are the training set's.
    return isinstance(stored, dict) and {'opponent_set': 'training', **stored} == config.to_json()


def train_opponents(
    config: OpponentTrainingConfig,
    out: Path,
    pairs: list[int] | None = None,
    jobs: int = 1,
    report: Callable[[str], None] = print,
) -> PolicyWeights | None:
    """Train the environment's pairs (all by default) into ``out``; merge them once all are there.

    A pair whose weights in ``out`` were trained with the same configuration is not retrained.
    Returns the merged weights (members in :attr:`PairPlan.members` order), or ``None`` while
    some pair is missing.

    Raises:
        ValueError: A pair index is out of range.
        RunDirectoryBusyError: Another training is writing to ``out``.
    """
    plan = config.plan
    chosen = list(range(len(plan.pairs))) if pairs is None else pairs
    for pair in chosen:
        if not 0 <= pair < len(plan.pairs):
            msg = f'{config.env} has pairs 0..{len(plan.pairs) - 1}, got {pair}'
            raise ValueError(msg)
    out.mkdir(parents=True, exist_ok=True)
    with RunDirectoryLock(out):
        return _train_pairs_held(config, out, chosen, jobs, report)


def _train_pairs_held(
    config: OpponentTrainingConfig, out: Path, chosen: list[int], jobs: int, report: Callable[[str], None]
) -> PolicyWeights | None:
    """:func:`train_opponents`, with ``out`` held."""
    plan = config.plan
    todo = [pair for pair in chosen if not _finished(out / f'pair{pair}.npz', config)]
    if todo:
        report(f'training {config.env} pairs {todo} ({config.total_steps:,} steps each, {jobs} at a time)')
        if jobs == 1:
            for pair in todo:
                report(f'wrote {_train_job(config, pair, out)}')
        else:
            # Spawned workers: each its own interpreter with one BLAS and one torch thread.
            with ProcessPoolExecutor(max_workers=jobs, mp_context=get_context('spawn')) as pool:
                for path in pool.map(_train_job, [config] * len(todo), todo, [out] * len(todo)):
                    report(f'wrote {path}')
    paths = [out / f'pair{pair}.npz' for pair in range(len(plan.pairs))]
    if not all(_finished(path, config) for path in paths):
        return None
    parts = [load_policy_weights(path) for path in paths]
    return PolicyWeights(
        names=tuple(name for part in parts for name in part.names),
        layers=tuple(
            (np.concatenate([p.layers[k][0] for p in parts]), np.concatenate([p.layers[k][1] for p in parts]))
            for k in range(len(parts[0].layers))
        ),
        action_sizes=parts[0].action_sizes,
        provenance={
            'members': list(plan.members),
            'config': config.to_json(),
            'kept': [
                {key: part.provenance.get(key) for key in ('pair', 'kept_step', 'kept_team_return')}
                for part in parts
            ],
        },
    )


def _revision() -> str:
    """The git revision of the working tree, with ``+dirty`` when it has uncommitted changes."""
    git = shutil.which('git')
    if git is None:
        return 'unknown'
    try:
        head = subprocess.run([git, 'rev-parse', 'HEAD'], capture_output=True, text=True, check=True).stdout
        dirty = subprocess.run(
            [git, 'status', '--porcelain', '--untracked-files=no'], capture_output=True, text=True, check=True
        ).stdout
    except (OSError, subprocess.CalledProcessError):
        return 'unknown'
    return head.strip() + ('+dirty' if dirty.strip() else '')


def add_parser(commands: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    """Register ``liom train-opponents``."""
    parser = commands.add_parser(
        'train-opponents',
        help='train the RL opponents of double speaker-listener or LBF in pairs (seeded, exact)',
    )
    parser.add_argument('--env', required=True, choices=list(PAIR_PLANS), help=config_help('env'))
    for f in dataclasses.fields(OpponentTrainingConfig):
        if f.name == 'env':
            continue
        flag = '--' + ('steps' if f.name == 'total_steps' else f.name.replace('_', '-'))
        default = RECOMMENDED['double_speaker_listener'].get(f.name, f.default)
        others = {env: values[f.name] for env, values in RECOMMENDED.items() if f.name in values}
        shown = ', '.join(f'{env}: {value}' for env, value in others.items()) if others else default
        parser.add_argument(
            flag,
            dest=f.name,
            type=type(default),
            default=None,
            help=f'{config_help(f.name)} (default: {shown})',
        )
    parser.add_argument(
        '--out',
        type=Path,
        default=None,
        help='directory of the pair weights and logs (default: runs/opponents/<env>)',
    )
    parser.add_argument('--pairs', type=int, nargs='*', default=None, help='pairs to train (default: all)')
    parser.add_argument('--jobs', type=int, default=2, help='pairs trained at a time, one process each')
    parser.add_argument(
        '--ship', action='store_true', help="write the merged weights into liom_env_node's weights directory"
    )
    parser.add_argument(
        '--report-episodes', type=int, default=500, help='episodes per seat order in the final comparison'
    )
    parser.set_defaults(run=_run)


def _run(arguments: argparse.Namespace) -> int:
    from liom_trainer.opponent_report import action_distances, member_comparisons

    given = {
        f.name: getattr(arguments, f.name)
        for f in dataclasses.fields(OpponentTrainingConfig)
        if f.name != 'env' and getattr(arguments, f.name) is not None
    }
    config = OpponentTrainingConfig.recommended(arguments.env, **given)
    revision = _revision()  # now: the tree may change while the pairs train
    out = arguments.out or Path('runs') / 'opponents' / (
        config.env + ('_held_out' if config.held_out else '')
    )
    if arguments.jobs < 1:
        msg = f'--jobs must be at least 1, got {arguments.jobs}'
        raise ValueError(msg)
    weights = train_opponents(config, out, arguments.pairs, arguments.jobs)
    if weights is None:
        print(f'some pairs of {config.env} are still untrained; rerun without --pairs to finish and merge')
        return 0
    weights = dataclasses.replace(weights, provenance={**weights.provenance, 'revision': revision})
    merged = out / config.weights_file
    save_policy_weights(merged, weights)
    print(f'merged {weights.members} policies into {merged}')
    shipped = shipped_weights(config.weights_file)
    if shipped.exists():
        same = _same_networks(load_policy_weights(shipped), weights)
        print(f'identical to the shipped weights ({shipped.name}): {"yes" if same else "no"}')
    comparisons = member_comparisons(
        config.env,
        weights,
        arguments.report_episodes,
        seed=config.seed + 1000,
        opponent_set=config.opponent_set,
    )
    print('member  partner  trained pair return      member random          margin  separated')
    for row in comparisons:
        print(
            f'{row.member:6d}  {row.partner:7d}  {_mean_ci(row.trained)}  {_mean_ci(row.random)}'
            f'  {row.margin:7.3f}  {row.separated}'
        )
    if not config.plan.speaks:
        spec = builtin_environment(config.env)
        family = deployed_family(config.env, weights, config.plan.members)
        observations = evaluate_pair(
            spec, family.member(0), family.member(1), 200, config.seed + 2000
        ).observations
        distance = action_distances(
            weights, observations, relative=config.env in FORAGING_VARIANTS, opponent_set=config.opponent_set
        )
        first = config.plan.members[0]
        print(
            'total-variation distance of action distributions '
            f'(ids 0-{first - 1} heuristics, {first}-{distance.shape[0] - 1} trained):'
        )
        print('      ' + ''.join(f'{k:6d}' for k in range(distance.shape[0])))
        for k, row in enumerate(distance):
            print(f'{k:6d}' + ''.join(f'{value:6.2f}' for value in row))
    if arguments.ship:
        target = shipped_weights(config.weights_file)
        save_policy_weights(target, weights)
        print(f'shipped {target.name} ({target.stat().st_size / 1024:.0f} KiB) into liom_env_node')
    return 0


def _same_networks(a: PolicyWeights, b: PolicyWeights) -> bool:
    """Same members, action sizes and every weight bit for bit (provenance aside)."""
    if (a.names, a.action_sizes, len(a.layers)) != (b.names, b.action_sizes, len(b.layers)):
        return False
    return all(
        np.array_equal(x, y)
        for (wa, ba), (wb, bb) in zip(a.layers, b.layers, strict=True)
        for x, y in ((wa, wb), (ba, bb))
    )


def _mean_ci(values: NDArray[np.float64]) -> str:
    return f'{values.mean():9.3f} +- {confidence_interval(values):6.3f}'
