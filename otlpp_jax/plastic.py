"""PLASTIC-Policy (paper, Fig. 1): LearnAboutPriorTeammate and acting with a library.

- `learn_about_prior_teammate`: train a DQN with one teammate for `total_timesteps` env steps
  (the shared DQN loop, `loop`), record every (s, s') it sees (Fig. 1 line 10; s' is the true
  next state, `final_observation` at an episode's end) and fit the teammate's
  nearest-neighbour team model on them (line 13). Returns the policy params (line 12), the
  team model and the run's metrics.
- `make_plastic`: PLASTIC-Policy acting as one jitted `lax.scan`: every step the greedy action
  of the argmax-belief library policy (`SelectAction`), then `UpdateBeliefs` on (s, s') over
  the stacked library. Transitions that cross an episode reset are never seen: s' is the final
  observation of the episode that ended, and the next s is the new episode's first.

Identification uses the paper's literal P(s' | m, s) (team_model: nearest recorded state over
all 12 features, its recorded s'_hat, ProbFromNoise over the teammate's x, y in metres). On the
surrogate it tells the five styles apart when the model data and the probing play come from a
similar agent policy (thousands of transitions, a few hundred steps; with the quick preset
helios and receptivity settle slowest, a median 428 and 520 steps). A displacement variant
((s' - s) vs (s'_hat - s_hat)) was measured weaker in every setting, so it is not offered.
Identification degrades when the agent policy that recorded a model's data differs much from
the one probing (e.g. near-random LearnAbout... data, probed by a greedy policy): the nearest
recorded states are then far from the probe's.

Entry points follow PureJaxRL: `make_*(config, env, env_params, ...) -> fn(key, ...)`, pure,
jittable and vmappable over keys (seeds); env params (teammates) and the library may also be
passed to `fn` as arguments (one compilation for many teammates; no baked-in constants). This
module takes any gymnax-style env; it imports no environment.
"""

import dataclasses

import jax
import jax.numpy as jnp
from flax import struct

from otlpp_jax import beliefs as beliefs_lib
from otlpp_jax import dqn, loop, team_model
from otlpp_jax.dqn import DQNConfig
from otlpp_jax.library import Library


def check_int(name, value, minimum):
    if isinstance(value, bool) or not isinstance(value, int) or value < minimum:
        raise ValueError(f"{name} must be an int >= {minimum}; got {value!r}")


def check_belief_params(eta, sigma):
    if not isinstance(eta, int | float) or not 0.0 < eta <= 1.0:
        raise ValueError(f"eta={eta!r} is outside (0, 1] (the paper uses 0.1)")
    if not isinstance(sigma, int | float) or not sigma > 0.0:
        raise ValueError(
            f"sigma={sigma!r} must be > 0 (metres of teammate position noise; the paper uses 4.0)"
        )


def check_dqn_config(config):
    if not isinstance(config, dqn.DQNConfig):
        raise ValueError(f"dqn must be a dqn.DQNConfig; got {type(config).__name__}")


def check_library(library, config: dqn.DQNConfig, env=None):
    """Eager checks that `library` can drive a `config`-shaped agent in `env` (ValueError)."""
    if not isinstance(library, Library):
        raise ValueError(f"library must be a library.Library; got {type(library).__name__}")
    models = library.team_models
    if len(library) == 0 or models.next_states.ndim != 3 or models.next_states.shape[0] == 0:
        raise ValueError(
            f"empty library ({len(library)} names, team model states of shape "
            f"{models.next_states.shape}); need at least one (policy, team model) entry"
        )
    num_models, num_rows, num_features = models.next_states.shape
    if num_models != len(library):
        raise ValueError(f"library has {len(library)} names but {num_models} team models")
    if num_rows == 0 or not bool(jnp.all(jnp.any(models.valid, axis=-1))):
        raise ValueError("every team model in the library needs at least one transition")
    if num_features != config.num_features:
        raise ValueError(
            f"library team models have {num_features} features but the DQN config has "
            f"num_features={config.num_features}"
        )
    if len(library.params) != config.num_layers:
        raise ValueError(
            f"library policies have {len(library.params)} layers; the config {config.num_layers}"
        )
    for i, layer in enumerate(library.params):
        want = (num_models, config.layer_sizes[i], config.layer_sizes[i + 1])
        if tuple(layer["kernel"].shape) != want:
            raise ValueError(
                f"library layer {i} kernels have shape {tuple(layer['kernel'].shape)}; expected "
                f"{want} (entries, layer sizes {config.layer_sizes})"
            )
    shape = getattr(env, "observation_shape", None)
    if shape is not None and tuple(shape) != (num_features,):
        raise ValueError(
            f"the env's observations have shape {tuple(shape)} but the library's states have "
            f"({num_features},)"
        )


def check_env(config: dqn.DQNConfig, env):
    shape = getattr(env, "observation_shape", None)
    if shape is not None and tuple(shape) != (config.num_features,):
        raise ValueError(
            f"the env's observations have shape {tuple(shape)}; the DQN config expects "
            f"({config.num_features},)"
        )
    actions = getattr(env, "num_actions", None)
    if actions is not None and actions != config.num_actions:
        raise ValueError(
            f"the env has {actions} actions; the DQN config has num_actions={config.num_actions}"
        )


# --- LearnAboutPriorTeammate --------------------------------------------------------------


@jax.tree_util.register_static
@dataclasses.dataclass(frozen=True)
class PriorTeammateConfig:
    """LearnAboutPriorTeammate (Fig. 1): a DQN trained for `total_timesteps` env steps with
    one teammate; its team model keeps at most `team_model_size` of the recorded pairs (all
    by default). The paper does not state how long library policies were trained."""

    dqn: DQNConfig = DQNConfig()
    total_timesteps: int = 500_000
    team_model_size: int | None = None

    def __post_init__(self):
        check_dqn_config(self.dqn)
        check_int("total_timesteps", self.total_timesteps, 1)
        if self.team_model_size is not None:
            check_int("team_model_size", self.team_model_size, 1)


def make_learn_about_prior_teammate(config: PriorTeammateConfig, env, env_params):
    """`train(key, env_params=env_params) -> loop.TrainOutput` with (s, s') in `metrics.obs` and
    `metrics.next_obs`: the jittable, vmappable part of LearnAboutPriorTeammate."""
    if not isinstance(config, PriorTeammateConfig):
        raise ValueError(f"config must be a PriorTeammateConfig; got {type(config).__name__}")
    check_env(config.dqn, env)

    def train(key, env_params=env_params):
        return loop.train_dqn(key, config.dqn, env, env_params, config.total_timesteps, record=True)

    return train


@struct.dataclass
class PriorTeammate:
    """One library entry's ingredients: policy params, team model, the training metrics."""

    params: tuple
    team_model: team_model.TeamModel
    metrics: loop.StepMetrics


def learn_about_prior_teammate(key, config: PriorTeammateConfig, env, env_params, train=None):
    """LearnAboutPriorTeammate (Fig. 1): (policy params, fitted team model, metrics).

    Runs the jitted training (pass `train`, a jitted `make_learn_about_prior_teammate`, to
    reuse one compilation across teammates), then fits the team model eagerly. `key` is split
    for training and the team model's subsample.
    """
    train_key, fit_key = jax.random.split(key)
    if train is None:
        train = jax.jit(make_learn_about_prior_teammate(config, env, env_params))
    out = train(train_key, env_params)
    metrics = out.metrics
    model = team_model.fit(
        metrics.obs, metrics.next_obs, max_size=config.team_model_size, key=fit_key
    )
    return PriorTeammate(
        params=out.train_state.params,
        team_model=model,
        metrics=metrics.replace(obs=None, next_obs=None),
    )


# --- PLASTIC-Policy acting ----------------------------------------------------------------


@jax.tree_util.register_static
@dataclasses.dataclass(frozen=True)
class PlasticConfig:
    """PLASTIC-Policy acting for `total_timesteps` env steps ("OTLPP Parameters": eta, sigma
    in metres of teammate position; `dqn` gives the library policies' network shape)."""

    dqn: DQNConfig = DQNConfig()
    total_timesteps: int = 500_000
    eta: float = beliefs_lib.ETA
    sigma: float = beliefs_lib.SIGMA

    def __post_init__(self):
        check_dqn_config(self.dqn)
        check_int("total_timesteps", self.total_timesteps, 1)
        check_belief_params(self.eta, self.sigma)


@struct.dataclass
class PlasticOutput:
    """Final beliefs and per-step metrics (`metrics.beliefs` after each step, `metrics.policy`
    the entry that chose each action)."""

    beliefs: jax.Array
    metrics: loop.StepMetrics


def make_step(config, env, env_params, library: Library, record=False):
    """One PLASTIC-Policy env step (Fig. 1: act with the most likely entry, update the beliefs),
    `loop.make_step`'s plastic actor; `config` is any config holding `dqn`, `eta` and `sigma`
    (PlasticConfig, OTLPPConfig, the experiments' ExperimentConfig)."""
    return loop.make_step(
        config.dqn,
        env,
        env_params,
        actor="plastic",
        library=library,
        eta=config.eta,
        sigma=config.sigma,
        record=record,
    )


def make_plastic(
    config: PlasticConfig, env, env_params, library: Library, prior=None, record=False
):
    """`run(key, env_params=env_params, library=library) -> PlasticOutput`: PLASTIC-Policy.

    `prior` is the initial belief (uniform by default, Fig. 3 `BehaviorPrior`). Bad configs
    and libraries raise ValueError here, before tracing. Under `jax.jit`, pass `library` as an
    argument (a closed-over library is baked into the program as constants). `record` adds the
    observed (s, s') to the metrics.
    """
    if not isinstance(config, PlasticConfig):
        raise ValueError(f"config must be a PlasticConfig; got {type(config).__name__}")
    check_env(config.dqn, env)
    check_library(library, config.dqn, env)
    prior = beliefs_lib.uniform(len(library)) if prior is None else jnp.asarray(prior)
    if prior.shape != (len(library),):
        raise ValueError(f"prior has shape {prior.shape}; the library has {len(library)} entries")

    def run(key, env_params=env_params, library=library):
        step = make_step(config, env, env_params, library, record=record)
        state = loop.init(key, env, env_params, beliefs=prior)
        state, metrics = loop.scan(step, state, config.total_timesteps)
        return PlasticOutput(beliefs=state.beliefs, metrics=metrics)

    return run
