"""The paper's HFO 2v2 task as data: features, actions, statuses, reward, field geometry.

One definition shared by `surrogate/` and `hfo_bridge/`, so a policy trained in the surrogate
runs unchanged against real HFO. Feature layout and normalisation follow LARG/HFO
`src/highlevel_feature_extractor.cpp` and `src/feature_extractor.cpp` for T=1 teammate and
O=2 opponents, playing offense; geometry follows rcssserver's default `ServerParam`s.
"""

import enum
import math

import jax.numpy as jnp

# --- Field geometry (rcssserver defaults, metres) -------------------------------------------
PITCH_HALF_LENGTH = 52.5
PITCH_HALF_WIDTH = 34.0
PITCH_WIDTH = 2 * PITCH_HALF_WIDTH
GOAL_HALF_WIDTH = 7.01  # goal_width 14.02
PLAYER_SIZE = 0.3
BALL_SIZE = 0.085
KICKABLE_MARGIN = 0.7
KICKABLE_AREA = PLAYER_SIZE + KICKABLE_MARGIN + BALL_SIZE  # SP.defaultKickableArea()

# --- Feature normalisation (feature_extractor.h / highlevel_feature_extractor.cpp) ----------
FEAT_MIN = -1.0
FEAT_MAX = 1.0
FEAT_INVALID = -2.0
OBSERVED_STAMINA_MAX = 8000.0
TOLERANCE_X = 0.1 * PITCH_HALF_LENGTH  # HFO lets positions run 10% past the half field
TOLERANCE_Y = 0.1 * PITCH_HALF_WIDTH
X_RANGE = (-TOLERANCE_X, PITCH_HALF_LENGTH + TOLERANCE_X)  # offense side
Y_RANGE = (-PITCH_HALF_WIDTH - TOLERANCE_Y, PITCH_HALF_WIDTH + TOLERANCE_Y)
MAX_DISTANCE = math.sqrt(PITCH_HALF_LENGTH**2 + PITCH_WIDTH**2)  # `maxR` in HFO
GOAL_CENTRE = (PITCH_HALF_LENGTH, 0.0)

NUM_TEAMMATES = 1
NUM_OPPONENTS = 2

# --- The 24 high-level features for T=1, O=2 (12 + 6T + 3O) ---------------------------------
FEATURE_NAMES = (
    "self_x",
    "self_y",
    "self_orientation",
    "ball_x",
    "ball_y",
    "able_to_kick",
    "goal_centre_proximity",
    "goal_centre_angle",
    "goal_opening_angle",
    "closest_opponent_proximity",
    "teammate_goal_opening_angle",
    "teammate_closest_opponent_proximity",
    "pass_opening_angle",
    "teammate_x",
    "teammate_y",
    "teammate_uniform_number",
    "opponent1_x",
    "opponent1_y",
    "opponent1_uniform_number",
    "opponent2_x",
    "opponent2_y",
    "opponent2_uniform_number",
    "last_action_success_possible",
    "stamina",
)
NUM_HFO_FEATURES = len(FEATURE_NAMES)
assert NUM_HFO_FEATURES == 12 + 6 * NUM_TEAMMATES + 3 * NUM_OPPONENTS
FEATURE_INDEX = {name: i for i, name in enumerate(FEATURE_NAMES)}

# The paper's 12-feature state ("State Space"), in the paper's order.
SELECTED_FEATURES = (0, 1, 2, 3, 4, 8, 9, 10, 11, 12, 13, 14)
NUM_FEATURES = len(SELECTED_FEATURES)
SELECTED_FEATURE_NAMES = tuple(FEATURE_NAMES[i] for i in SELECTED_FEATURES)

# The team model's distance uses the teammate's coordinates only ("OTLPP Parameters").
TEAMMATE_XY_FEATURES = (FEATURE_INDEX["teammate_x"], FEATURE_INDEX["teammate_y"])
TEAMMATE_XY_IN_STATE = tuple(SELECTED_FEATURES.index(i) for i in TEAMMATE_XY_FEATURES)


class Action(enum.IntEnum):
    """The paper's 11 actions ("Action Space"), each built on HFO's high-level actions."""

    SHOOT = 0
    SHORT_DRIBBLE = 1
    LONG_DRIBBLE = 2
    PASS = 3
    NOOP = 4  # held for NOOP_HOLD_STEPS steps
    GO_TO_BALL = 5
    GO_TO_GOAL = 6
    GO_TO_TEAMMATE = 7
    GO_AWAY_FROM_TEAMMATE = 8
    GO_TO_NEAREST_OPPONENT = 9
    GO_AWAY_FROM_OPPONENT = 10


NUM_ACTIONS = len(Action)
NOOP_HOLD_STEPS = 4
KICK_ACTIONS = (Action.SHOOT, Action.SHORT_DRIBBLE, Action.LONG_DRIBBLE, Action.PASS)
# A kick without the ball is not wasted: the agent goes for the ball instead.
NO_BALL_FALLBACK = Action.GO_TO_BALL


def resolve_action(action, able_to_kick):
    """The action actually executed: a kick action without the ball becomes NO_BALL_FALLBACK.

    Works on Python ints, NumPy and JAX values alike (jittable); `able_to_kick` is a bool.
    """
    is_kick = jnp.isin(action, jnp.asarray(KICK_ACTIONS))
    return jnp.where(is_kick & ~jnp.asarray(able_to_kick, bool), int(NO_BALL_FALLBACK), action)


class Status(enum.IntEnum):
    """HFO's game status enum (hfo/hfo.py)."""

    IN_GAME = 0
    GOAL = 1
    CAPTURED_BY_DEFENSE = 2
    OUT_OF_BOUNDS = 3
    OUT_OF_TIME = 4
    SERVER_DOWN = 5


TERMINAL_STATUSES = (
    Status.GOAL,
    Status.CAPTURED_BY_DEFENSE,
    Status.OUT_OF_BOUNDS,
    Status.OUT_OF_TIME,
)
GOAL_REWARD = 1000.0
IN_GAME_REWARD = -1.0
FAILURE_REWARD = -1000.0


def reward(status):
    """The paper's reward ("Reward Function"): +1000 goal, -1 in game, -1000 otherwise."""
    status = jnp.asarray(status)
    return jnp.where(
        status == Status.GOAL,
        GOAL_REWARD,
        jnp.where(status == Status.IN_GAME, IN_GAME_REWARD, FAILURE_REWARD),
    ).astype(jnp.float32)


def normalize(value, low, high):
    """HFO's `FeatureExtractor::normalize`: clip to [low, high], map linearly to [-1, 1]."""
    scaled = (jnp.clip(value, low, high) - low) / (high - low) * (FEAT_MAX - FEAT_MIN) + FEAT_MIN
    return jnp.clip(scaled, FEAT_MIN, FEAT_MAX)  # float32 rounding may overshoot by an ulp


def unnormalize(feature, low, high):
    """Inverse of `normalize` (HFO's `FeatureExtractor::unnormalize`)."""
    feature = jnp.clip(feature, FEAT_MIN, FEAT_MAX)
    return (feature - FEAT_MIN) / (FEAT_MAX - FEAT_MIN) * (high - low) + low


def teammate_position(state):
    """Teammate (x, y) in metres from a 12-feature state (the team model's coordinates)."""
    x = unnormalize(state[..., TEAMMATE_XY_IN_STATE[0]], *X_RANGE)
    y = unnormalize(state[..., TEAMMATE_XY_IN_STATE[1]], *Y_RANGE)
    return jnp.stack([x, y], axis=-1)


def select_features(hfo_features):
    """The paper's 12-feature state from HFO's 24 high-level features (last axis)."""
    return jnp.asarray(hfo_features)[..., jnp.asarray(SELECTED_FEATURES)]
