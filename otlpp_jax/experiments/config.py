"""The experiment config: one frozen dataclass, three presets, overrides from a file or flags.

`resolve(preset, overrides)` is the only way a run gets its config: the preset's values, then
the overrides (a JSON file's object and/or `key=value` flags; `dqn.<field>` reaches into the
DQN), every value type-checked and range-checked before anything is compiled.
"""

import dataclasses
import json
import pathlib
import types
import typing

from otlpp_jax import beliefs
from otlpp_jax.dqn import DQNConfig
from surrogate import styles

TEAMMATES = ("agent2d", "helios", "aut", "gliders", "receptivity")

# The paper's published goal fractions (Table: average over 100,000 episodes, 4-entry library).
PAPER_RESULTS = {
    "agent2d": {"plastic": 0.37, "otlpp": 0.40},
    "helios": {"plastic": 0.61, "otlpp": 0.62},
    "aut": {"plastic": 0.55, "otlpp": 0.58},
    "gliders": {"plastic": 0.53, "otlpp": 0.51},
    "receptivity": {"plastic": 0.47, "otlpp": 0.52},
}


@dataclasses.dataclass(frozen=True)
class ExperimentConfig:
    """The paper's protocol (Results section) with its sizes as defaults.

    - `teammates`: the library's teammate styles (each is also left out in turn);
    - `unseen`: extra teammates drawn by `surrogate.random_style`, played with the full library;
    - `seeds`: runs per (method, teammate), a vmapped (and sharded) axis; `seed`: the root seed;
    - `library_timesteps`: LearnAboutPriorTeammate's training per entry (the paper does not say);
      `team_model_size`: transitions its team model keeps (all if None);
    - `learn_timesteps`: env steps of each method's run; a snapshot every `snapshot_every`
      steps is scored over `eval_games` greedy games (`eval_envs` in parallel);
    - `identify_games`, `belief_threshold`: OTLPP's identification (Fig. 3 line 15);
    - `identification_steps`: length of the identification study's belief trajectories;
    - `dqn`: the network and learner (the paper's "Deep Q-Network Parameters").
    """

    preset: str = "paper"
    teammates: tuple[str, ...] = TEAMMATES
    unseen: int = 0
    seeds: int = 10  # the paper does not say how many runs its curves average
    seed: int = 0
    library_timesteps: int = 500_000
    team_model_size: int | None = None
    learn_timesteps: int = 500_000  # the paper's figure has no step axis; 500k as for the library
    snapshot_every: int = 25_000  # not stated either: 21 snapshots per run
    eval_games: int = 200
    eval_envs: int = 25
    identify_games: int = 25
    belief_threshold: float | None = None
    identification_steps: int = 5_000  # not in the paper (an added study): about 25 games
    eta: float = beliefs.ETA
    sigma: float = beliefs.SIGMA
    dqn: DQNConfig = DQNConfig()

    def __post_init__(self):
        check_types(self)
        if self.preset not in PRESETS_KNOWN:
            raise ValueError(f"unknown preset {self.preset!r}; valid presets: {PRESETS_KNOWN}")
        unknown = [name for name in self.teammates if name not in styles.STYLES]
        if unknown or len(self.teammates) < 2 or len(set(self.teammates)) != len(self.teammates):
            raise ValueError(
                f"teammates={list(self.teammates)}: need at least 2 distinct named styles "
                f"(leave-one-out needs a library of the others); unknown: {unknown}; "
                f"valid: {sorted(styles.STYLES)}"
            )
        minimums = {
            "unseen": 0,
            "seeds": 1,
            "seed": 0,
            "library_timesteps": 1,
            "learn_timesteps": 1,
            "snapshot_every": 1,
            "eval_games": 1,
            "eval_envs": 1,
            "identify_games": 1,
            "identification_steps": 1,
        }
        for name, minimum in minimums.items():
            if getattr(self, name) < minimum:
                raise ValueError(f"{name} must be >= {minimum}; got {getattr(self, name)}")
        for name in ("learn_timesteps", "library_timesteps"):
            if getattr(self, name) % self.snapshot_every:
                raise ValueError(
                    f"{name}={getattr(self, name)} must be a multiple of "
                    f"snapshot_every={self.snapshot_every} (runs are chunked at snapshots)"
                )
        if self.team_model_size is not None and self.team_model_size < 1:
            raise ValueError(f"team_model_size must be None or >= 1; got {self.team_model_size}")
        if self.belief_threshold is not None and not 0.0 < self.belief_threshold <= 1.0:
            raise ValueError(f"belief_threshold={self.belief_threshold} is outside (0, 1]")
        if not 0.0 < self.eta <= 1.0 or not self.sigma > 0.0:
            raise ValueError(f"need eta in (0, 1] and sigma > 0; got {self.eta}, {self.sigma}")

    @property
    def num_snapshots(self):
        """Snapshots per run: step 0 and one every `snapshot_every` steps."""
        return self.learn_timesteps // self.snapshot_every + 1

    def to_json(self):
        """The config as a JSON-ready dict (what `config.json` of a run directory holds)."""
        return dataclasses.asdict(self)


PRESETS_KNOWN = ("demo", "quick", "paper", "tiny")

PRESETS = {
    # The paper's sizes (its DQN, 200-game snapshots, 25 identification games).
    "paper": {},
    # The same qualitative picture on 2 CPU cores in under an hour (sizes measured in issue 4:
    # a 64x64 DQN learns ~4,200 seed-steps/s for 5 vmapped seeds; greedy evaluation, 75-430
    # steps a game, is the largest cost, hence 100 games at 4 snapshots). The library is
    # cheap (5 entries in one vmapped scan: 1M steps each in 15 minutes), and its entries
    # specialise only with long training: at 100,000 steps the entries of self-sufficient
    # teammates learn nearly nothing (cross-play diagonal 2/5), at 1M 4/5 (seed 1: 2/5). Team
    # models keep 50,000 of the 1M pairs; identification takes the paper's 25 games (with
    # 1M-step entries, 10 games identified 21/25 runs right, 25 games 24/25). 10 seeds (58
    # minutes, 5 take 37): at step 0 the from-scratch DQN is its untrained network, whose
    # greedy score varies by 0.15 sd between initialisations, so 5 seeds left the jump-start
    # check a draw (3/5; 10 seeds: 5/5).
    "quick": {
        "seeds": 10,
        "library_timesteps": 1_000_000,
        "team_model_size": 50_000,
        "learn_timesteps": 30_000,
        "snapshot_every": 10_000,
        "eval_games": 100,
        "dqn": {
            "hidden_sizes": (64, 64),
            "learning_starts": 1_000,
            "buffer_size": 50_000,
            "exploration_steps": 30_000,
        },
    },
    # Every stage and file of a run in under 10 minutes on 2 cores.
    "demo": {
        "seeds": 2,
        "library_timesteps": 20_000,
        "team_model_size": 5_000,
        "learn_timesteps": 5_000,
        "snapshot_every": 2_500,
        "eval_games": 40,  # not the paper's 200: evaluation is the demo's largest cost
        "eval_envs": 20,  # 40 games as 2 per env
        "identify_games": 5,
        "identification_steps": 1_000,
        "unseen": 1,
        "dqn": {
            "hidden_sizes": (64, 64),
            "learning_starts": 1_000,
            "buffer_size": 20_000,
            "exploration_steps": 10_000,
        },
    },
    # The test suite's: seconds per stage, every file written.
    "tiny": {
        "seeds": 2,
        "library_timesteps": 300,
        "learn_timesteps": 200,
        "snapshot_every": 100,
        "eval_games": 6,
        "eval_envs": 3,
        "identify_games": 2,
        "identification_steps": 60,
        "dqn": {
            "hidden_sizes": (16,),
            "batch_size": 8,
            "learning_starts": 50,
            "buffer_size": 256,
            "exploration_steps": 100,
            "target_network_frequency": 20,
        },
    },
}
assert set(PRESETS) == set(PRESETS_KNOWN)


def resolve(preset, overrides=None):
    """The config of `preset` with `overrides` (a dict; `dqn` may be a dict of DQN fields).

    Raises ValueError naming any unknown preset or key, or a value of the wrong type.
    """
    if preset not in PRESETS:
        raise ValueError(f"unknown preset {preset!r}; valid presets: {sorted(PRESETS)}")
    values = merge({"preset": preset, **PRESETS[preset]}, overrides or {})
    values["dqn"] = make_dqn(values.get("dqn", {}))
    fields = {f.name for f in dataclasses.fields(ExperimentConfig)}
    unknown = sorted(set(values) - fields)
    if unknown:
        raise ValueError(f"unknown config keys {unknown}; valid keys: {sorted(fields)}")
    return ExperimentConfig(**{k: coerce(ExperimentConfig, k, v) for k, v in values.items()})


def merge(base, overrides):
    """`base` updated by `overrides`, one level deep for the nested `dqn` dict."""
    if not isinstance(overrides, dict):
        raise ValueError(f"overrides must be a mapping of config keys; got {overrides!r}")
    merged = dict(base)
    for key, value in overrides.items():
        if key == "dqn" and isinstance(value, dict):
            merged["dqn"] = {**merged.get("dqn", {}), **value}
        else:
            merged[key] = value
    return merged


def make_dqn(values):
    """A DQNConfig from a dict of its fields, each type-checked."""
    if isinstance(values, DQNConfig):
        return values
    if not isinstance(values, dict):
        raise ValueError(f"dqn must be a mapping of DQNConfig fields; got {values!r}")
    fields = {f.name for f in dataclasses.fields(DQNConfig)}
    unknown = sorted(set(values) - fields)
    if unknown:
        raise ValueError(f"unknown dqn keys {unknown}; valid keys: {sorted(fields)}")
    return DQNConfig(**{k: coerce(DQNConfig, k, v) for k, v in values.items()})


def coerce(cls, name, value):
    """`value` as field `name` of `cls` expects it: lists become tuples, ints may be floats;
    anything else of the wrong type is a ValueError naming the field and the expected type."""
    hint = typing.get_type_hints(cls)[name]
    if not matches(hint, value):
        label = "dqn." + name if cls is DQNConfig else name
        raise ValueError(f"config {label}={value!r} has the wrong type; expected {describe(hint)}")
    if isinstance(value, list):
        return tuple(value)
    if hint is float or float in typing.get_args(hint):
        return float(value) if isinstance(value, int) and not isinstance(value, bool) else value
    return value


def matches(hint, value):
    """Whether `value` fits the annotation `hint` (int, float, str, tuple[T, ...], optionals)."""
    origin = typing.get_origin(hint)
    if origin in (typing.Union, types.UnionType):
        return any(matches(option, value) for option in typing.get_args(hint))
    if hint is type(None):
        return value is None
    if origin is tuple:
        (item, _) = typing.get_args(hint)
        return isinstance(value, list | tuple) and all(matches(item, v) for v in value)
    if hint is float:
        return isinstance(value, int | float) and not isinstance(value, bool)
    if hint is int:
        return isinstance(value, int) and not isinstance(value, bool)
    if isinstance(hint, type) and dataclasses.is_dataclass(hint):
        return isinstance(value, hint)
    return isinstance(value, hint)


def describe(hint):
    """A readable name for an annotation (`int | None`, `list of int`)."""
    origin = typing.get_origin(hint)
    if origin in (typing.Union, types.UnionType):
        return " or ".join(describe(option) for option in typing.get_args(hint))
    if origin is tuple:
        return f"a list of {describe(typing.get_args(hint)[0])}"
    return "null" if hint is type(None) else hint.__name__


def check_types(config):
    """Every field of an ExperimentConfig built directly (not via `resolve`) has its type."""
    for field in dataclasses.fields(config):
        value = getattr(config, field.name)
        if not matches(typing.get_type_hints(ExperimentConfig)[field.name], value):
            raise ValueError(
                f"config {field.name}={value!r} has the wrong type; expected "
                f"{describe(typing.get_type_hints(ExperimentConfig)[field.name])}"
            )


def parse_overrides(pairs):
    """`["seeds=3", "dqn.hidden_sizes=[64, 64]"]` -> a nested overrides dict.

    Values are JSON (`3`, `0.5`, `null`, `[64, 64]`); anything that is not JSON is a string.
    """
    overrides = {}
    for pair in pairs:
        key, sep, text = pair.partition("=")
        if not sep or not key:
            raise ValueError(f"--set expects key=value; got {pair!r}")
        try:
            value = json.loads(text)
        except json.JSONDecodeError:
            value = text
        head, _, field = key.partition(".")
        if field:
            if head != "dqn":
                raise ValueError(f"--set {key}: only dqn.<field> is nested; got {head!r}")
            overrides.setdefault("dqn", {})[field] = value
        else:
            overrides[key] = value
    return overrides


def load_overrides(path):
    """The overrides in a JSON config file (an object of config keys)."""
    path = pathlib.Path(path)
    try:
        overrides = json.loads(path.read_text())
    except FileNotFoundError as error:
        raise ValueError(f"config file {path} does not exist") from error
    except json.JSONDecodeError as error:
        raise ValueError(f"config file {path} is not valid JSON: {error}") from error
    if not isinstance(overrides, dict):
        raise ValueError(f"config file {path} must hold a JSON object of config keys")
    return overrides


def from_json(values):
    """The ExperimentConfig saved by `to_json` (a run directory's `config.json`)."""
    values = dict(values)
    values["dqn"] = make_dqn(values.get("dqn", {}))
    return ExperimentConfig(
        **{k: coerce(ExperimentConfig, k, v) if k != "dqn" else v for k, v in values.items()}
    )
