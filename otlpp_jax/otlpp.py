"""OTLPP (paper, Fig. 3) and the from-scratch DQN it is compared with.

OTLPP: identify the teammate with PLASTIC-Policy for `identify_games` games (Fig. 3 lines
9-15; the paper stops "at the end of the 25th game"; optionally earlier, once one belief
reaches `belief_threshold`), `TransferKnowledge` from the most likely library policy into a
fresh DQN (Fig. 2: all layers by default, or the first `num_layers`, optionally freezing the
first `frozen_layers`), reset the episode ("Initialize s once again") and keep learning with
the DQN loop for `total_timesteps` env steps (lines 19-25), the same loop as from scratch.

`make_train(config, env, env_params, library) -> train(key, env_params, library)` and
`make_train_scratch(config, env, env_params) -> train(key, env_params)` are PureJaxRL-shaped:
pure, jittable and vmappable over seeds (`jax.vmap(train)(keys)`). Identification runs in a
`lax.while_loop` (its length varies by seed); the learning phase's step axis is the same for
every seed and method, so learning curves line up step for step.
"""

import dataclasses

import jax
from flax import struct

from otlpp_jax import beliefs as beliefs_lib
from otlpp_jax import dqn, loop, plastic, transfer
from otlpp_jax.dqn import DQNConfig
from otlpp_jax.library import Library
from otlpp_jax.plastic import (
    check_belief_params,
    check_dqn_config,
    check_env,
    check_int,
    check_library,
)


@jax.tree_util.register_static
@dataclasses.dataclass(frozen=True)
class ScratchConfig:
    """The from-scratch DQN (the paper's RL baseline): `total_timesteps` env steps."""

    dqn: DQNConfig = DQNConfig()
    total_timesteps: int = 500_000

    def __post_init__(self):
        check_dqn_config(self.dqn)
        check_int("total_timesteps", self.total_timesteps, 1)


def make_train_scratch(config: ScratchConfig, env, env_params):
    """`train(key, env_params=env_params) -> loop.TrainOutput`: a fresh DQN learning in `env`."""
    if not isinstance(config, ScratchConfig):
        raise ValueError(f"config must be a ScratchConfig; got {type(config).__name__}")
    check_env(config.dqn, env)

    def train(key, env_params=env_params):
        return loop.train_dqn(key, config.dqn, env, env_params, config.total_timesteps)

    return train


@jax.tree_util.register_static
@dataclasses.dataclass(frozen=True)
class OTLPPConfig:
    """OTLPP's options ("OTLPP Parameters", "Parameter Sharing").

    - `identify_games`: games of PLASTIC-Policy before transfer (paper: 25);
    - `belief_threshold`: if set, stop identifying as soon as one belief reaches it (still at
      most `identify_games` games);
    - `identify_max_steps`: optional cap on identification env steps (for envs without an
      episode limit);
    - `eta`, `sigma`: UpdateBeliefs' parameters (sigma in metres of teammate position);
    - `num_layers`: layers transferred from the input (None: all, the paper's choice);
    - `frozen_layers`: the first k layers kept frozen while learning (k <= transferred layers);
      set it here, not on `dqn` (whose `frozen_layers` must stay 0);
    - `total_timesteps`: env steps of the learning phase after transfer.
    """

    dqn: DQNConfig = DQNConfig()
    total_timesteps: int = 500_000
    identify_games: int = 25
    belief_threshold: float | None = None
    identify_max_steps: int | None = None
    eta: float = beliefs_lib.ETA
    sigma: float = beliefs_lib.SIGMA
    num_layers: int | None = None
    frozen_layers: int = 0

    def __post_init__(self):
        check_dqn_config(self.dqn)
        check_int("total_timesteps", self.total_timesteps, 1)
        check_int("identify_games", self.identify_games, 1)
        if self.belief_threshold is not None and (
            not isinstance(self.belief_threshold, int | float)
            or not 0.0 < self.belief_threshold <= 1.0
        ):
            raise ValueError(f"belief_threshold={self.belief_threshold!r} is outside (0, 1]")
        if self.identify_max_steps is not None:
            check_int("identify_max_steps", self.identify_max_steps, 1)
        check_belief_params(self.eta, self.sigma)
        total = self.dqn.num_layers
        if self.num_layers is not None and (
            isinstance(self.num_layers, bool)
            or not isinstance(self.num_layers, int)
            or not 1 <= self.num_layers <= total
        ):
            raise ValueError(
                f"num_layers={self.num_layers!r} must be None (all) or an int in [1, {total}] "
                f"for a {total}-layer network"
            )
        if self.dqn.frozen_layers != 0:
            raise ValueError(
                f"dqn.frozen_layers={self.dqn.frozen_layers}: set OTLPPConfig.frozen_layers "
                "instead (it applies to the learning phase after transfer)"
            )
        transferred = total if self.num_layers is None else self.num_layers
        if (
            isinstance(self.frozen_layers, bool)
            or not isinstance(self.frozen_layers, int)
            or not 0 <= self.frozen_layers <= transferred
        ):
            raise ValueError(
                f"frozen_layers={self.frozen_layers!r} must be an int in [0, {transferred}] "
                f"(at most the {transferred} transferred layers)"
            )

    @property
    def learner(self) -> DQNConfig:
        """The DQN config of the learning phase (with the frozen layers)."""
        return dataclasses.replace(self.dqn, frozen_layers=self.frozen_layers)


@struct.dataclass
class Identification:
    """The identification phase: beliefs at its end, the chosen entry, its length and score."""

    beliefs: jax.Array
    policy: jax.Array
    steps: jax.Array
    games: jax.Array
    goals: jax.Array


@struct.dataclass
class OTLPPOutput:
    """`train_state` at the end of learning, `metrics` of the learning phase (leading step
    axis), `identification`, and `transferred_params`, the DQN right after TransferKnowledge
    (before any learning: the learning curve's snapshot 0)."""

    train_state: dqn.TrainState
    metrics: loop.StepMetrics
    identification: Identification
    transferred_params: tuple


def make_start(config: OTLPPConfig, env, env_params, library: Library, prior=None):
    """`start(key, env_params=env_params, library=library, prior=prior) -> (loop.LoopState,
    Identification)`: OTLPP up to its learning phase (Fig. 3 lines 1-18): identify, transfer,
    a fresh episode.

    The returned carry is a "dqn"-actor learner starting from the transferred params
    (`state.train_state.params`: the learning curve's snapshot 0); `loop.scan` of
    `loop.make_step(config.learner, ...)` continues it, in one scan or in chunks. Bad configs
    and libraries (empty, wrong feature dimension or network shape) raise ValueError here.
    """
    if not isinstance(config, OTLPPConfig):
        raise ValueError(f"config must be an OTLPPConfig; got {type(config).__name__}")
    check_env(config.dqn, env)
    check_library(library, config.dqn, env)
    prior = beliefs_lib.uniform(len(library)) if prior is None else jax.numpy.asarray(prior)
    if prior.shape != (len(library),):
        raise ValueError(f"prior has shape {prior.shape}; the library has {len(library)} entries")

    def identified(state):
        stop = state.games >= config.identify_games
        if config.belief_threshold is not None:
            stop |= jax.numpy.max(state.beliefs) >= config.belief_threshold
        if config.identify_max_steps is not None:
            stop |= state.step >= config.identify_max_steps
        return stop

    def start(key, env_params=env_params, library=library, prior=prior):
        identify_key, init_key, learn_key = jax.random.split(key, 3)
        identify_step = plastic.make_step(config, env, env_params, library)
        state = loop.init(identify_key, env, env_params, beliefs=prior)
        state = loop.run_until(identify_step, state, identified)
        chosen = beliefs_lib.select_policy(state.beliefs)
        identification = Identification(
            beliefs=state.beliefs,
            policy=chosen,
            steps=state.step,
            games=state.games,
            goals=state.goals,
        )
        fresh = dqn.init_params(init_key, config.learner)
        params = transfer.transfer_knowledge(library.policy(chosen), fresh, config.num_layers)
        learner = loop.init_learner(learn_key, config.learner, env, env_params, params=params)
        return learner, identification

    return start


def make_train(config: OTLPPConfig, env, env_params, library: Library, prior=None):
    """`train(key, env_params=env_params, library=library) -> OTLPPOutput` (Fig. 3): `make_start`,
    then `config.total_timesteps` env steps of DQN learning in one scan.

    Bad configs and libraries raise ValueError here, before tracing. Under `jax.jit`, pass
    `library` as an argument (a closed-over library is baked into the program as constants).
    """
    start = make_start(config, env, env_params, library, prior)

    def train(key, env_params=env_params, library=library):
        state, identification = start(key, env_params, library)
        transferred = state.train_state.params
        step = loop.make_step(config.learner, env, env_params, actor="dqn")
        state, metrics = loop.scan(step, state, config.total_timesteps)
        return OTLPPOutput(
            train_state=state.train_state,
            metrics=metrics,
            identification=identification,
            transferred_params=transferred,
        )

    return train
