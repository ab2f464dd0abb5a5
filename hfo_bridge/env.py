"""Real HFO behind the task contract (`otlpp_jax.task`): the same observations, actions, reward
and statuses as the surrogate, so a policy trained there plays here unchanged.

`HFOEnv` wraps a connected `hfo.HFOEnvironment` (HIGH_LEVEL_FEATURE_SET, 24 features for one
teammate and two opponents). Each of the paper's 11 actions becomes one HFO high-level action
for one server cycle, as in `surrogate/actions.py`; NOOP is held `task.NOOP_HOLD_STEPS` cycles;
a kick without the ball becomes `task.NO_BALL_FALLBACK`. HFO resets trials itself: after a
terminal status the features already describe the next trial (HFO's step runs three NOOPs
past the end), so `info["final_observation"]` is that first state, flagged invalid.
`GymEnv` is the same behind Gymnasium's `Env` API (the `gym` extra).
"""

import math

import numpy as np

from hfo_bridge.link import LinkDown, LocalLink, ProcessLink
from otlpp_jax import task

A = task.Action
F = task.FEATURE_INDEX
TEAMMATE_UNUM = 7  # HFO's NPC teammate in the 2v2 (the agent is 11)
AWAY_DISTANCE = 10.0  # metres, as the surrogate's GO_AWAY_* actions
FIELD_MARGIN = 1.0  # targets kept this far inside the attacking half (surrogate's clamp)
# bin/HFO's start-of-trial lag: HFO's 3 post-trial NOOPs less the referee's reset cycle.
TRIAL_START_CYCLES = 2

# HFO action ids (hfo/hfo.py); fixed by HFO's C API, so no import of `hfo` is needed here.
HFO_ACTIONS = dict(MOVE_TO=5, DRIBBLE_TO=6, INTERCEPT=7, SHOOT=9, PASS=10, DRIBBLE=11, NOOP=13)
ServerDown = LinkDown  # the server (or the child holding the agent) is gone
# task.reward once per status: the per-step path stays free of array dispatch.
REWARDS = {int(status): float(task.reward(status)) for status in task.Status}


def _clip(value, low, high):
    return low if value < low else high if value > high else value


def normalize_xy(x, y):
    """Metres to HFO's normalised coordinates; MOVE_TO/DRIBBLE_TO use the features' scale.

    Plain floats: NumPy's scalar calls would cost more than the rest of a step."""
    (x_low, x_high), (y_low, y_high) = task.X_RANGE, task.Y_RANGE
    nx = (_clip(float(x), x_low, x_high) - x_low) / (x_high - x_low)
    ny = (_clip(float(y), y_low, y_high) - y_low) / (y_high - y_low)
    return 2 * nx - 1, 2 * ny - 1


def unnormalize_xy(features, index):
    """Metres (x, y) of the position whose normalised x is at `features[index]`."""
    (x_low, x_high), (y_low, y_high) = task.X_RANGE, task.Y_RANGE
    fx = _clip(float(features[index]), task.FEAT_MIN, task.FEAT_MAX)
    fy = _clip(float(features[index + 1]), task.FEAT_MIN, task.FEAT_MAX)
    return (fx + 1) / 2 * (x_high - x_low) + x_low, (fy + 1) / 2 * (y_high - y_low) + y_low


def away_from(me, other, distance=AWAY_DISTANCE):
    """A point `distance` m from `me` straight away from `other`, kept inside the half field."""
    dx, dy = me[0] - other[0], me[1] - other[1]
    norm = math.hypot(dx, dy)
    ux, uy = (dx / norm, dy / norm) if norm > 1e-6 else (-1.0, 0.0)
    y_max = task.PITCH_HALF_WIDTH - FIELD_MARGIN
    x = _clip(me[0] + ux * distance, FIELD_MARGIN, task.PITCH_HALF_LENGTH - FIELD_MARGIN)
    return x, _clip(me[1] + uy * distance, -y_max, y_max)


def resolve(action, able_to_kick):
    """`task.resolve_action` for Python ints (no array dispatch on the per-step path)."""
    if action in task.KICK_ACTIONS and not able_to_kick:
        return int(task.NO_BALL_FALLBACK)
    return int(action)


GOAL = normalize_xy(*task.GOAL_CENTRE)
SELECTED = np.array(task.SELECTED_FEATURES)
SIMPLE_COMMANDS = {
    A.SHOOT: (HFO_ACTIONS["SHOOT"], ()),
    A.SHORT_DRIBBLE: (HFO_ACTIONS["DRIBBLE"], ()),
    A.LONG_DRIBBLE: (HFO_ACTIONS["DRIBBLE_TO"], GOAL),
    A.NOOP: (HFO_ACTIONS["NOOP"], ()),
    A.GO_TO_BALL: (HFO_ACTIONS["INTERCEPT"], ()),
    A.GO_TO_GOAL: (HFO_ACTIONS["MOVE_TO"], GOAL),
}


def hfo_command(action, features):
    """(HFO action id, params) for a resolved task `action` given the 24 `features`.

    As the surrogate's actions: SHOOT, DRIBBLE (short), DRIBBLE_TO the goal (long), PASS to
    the teammate, NOOP, INTERCEPT (the surrogate's GO_TO_BALL runs to the intercept point),
    MOVE_TO the goal centre, the teammate, the nearest opponent, or 10 m away from either.
    """
    if action in SIMPLE_COMMANDS:
        return SIMPLE_COMMANDS[action]
    if action == A.PASS:
        unum = int(features[F["teammate_uniform_number"]])
        return HFO_ACTIONS["PASS"], (float(unum if unum > 0 else TEAMMATE_UNUM),)
    # HFO lists opponents nearest first.
    if action in (A.GO_TO_TEAMMATE, A.GO_TO_NEAREST_OPPONENT):
        index = F["teammate_x"] if action == A.GO_TO_TEAMMATE else F["opponent1_x"]
        return HFO_ACTIONS["MOVE_TO"], normalize_xy(*unnormalize_xy(features, index))
    index = F["teammate_x"] if action == A.GO_AWAY_FROM_TEAMMATE else F["opponent1_x"]
    me = unnormalize_xy(features, F["self_x"])
    target = away_from(me, unnormalize_xy(features, index))
    return HFO_ACTIONS["MOVE_TO"], normalize_xy(*target)


def check_action(action):
    """The action as an int; ValueError naming the valid ones otherwise."""
    value = np.asarray(action)
    if (
        value.shape != ()
        or not np.issubdtype(value.dtype, np.integer)
        or not 0 <= value < task.NUM_ACTIONS
    ):
        raise ValueError(
            f"action {action!r} is not a valid action: expected an integer in "
            f"0..{task.NUM_ACTIONS - 1} ({', '.join(a.name for a in A)})"
        )
    return int(value)


class HFOEnv:
    """The task contract over a `link` to an agent connected to a real (or fake) server."""

    num_actions = task.NUM_ACTIONS
    observation_shape = (task.NUM_FEATURES,)

    def __init__(self, link, frames_per_trial=1000):
        self.link = link
        self.frames_per_trial = frames_per_trial
        self.features = self._check(link.features())
        self.episode_steps = 0
        self.episode_cycles = 0

    @classmethod
    def connect(cls, server, timeout=60.0, in_process=False):
        """Connect an agent to a started `launcher.Server`; returns at the first trial.

        By default HFO's client runs in a child process (ServerDown if the server or the
        client fails); `in_process` runs it here, without a process hop per cycle, in a
        process that must end after a ServerDown (see `hfo_bridge.link`)."""
        link = LocalLink.connect(server) if in_process else ProcessLink(server, timeout)
        return cls(link, server.frames_per_trial)

    @staticmethod
    def _check(features):
        if features.shape != (task.NUM_HFO_FEATURES,):
            raise ValueError(
                f"HFO sent {features.shape[0]} high-level features; the task needs "
                f"{task.NUM_HFO_FEATURES} (one teammate, two opponents: is the server 2v2?)"
            )
        return features

    def observe(self):
        """The paper's 12-feature observation of the current state."""
        return self.features[SELECTED]

    def step(self, action):
        """One agent decision: (obs, reward, terminated, truncated, info), surrogate-style."""
        action = check_action(action)
        kickable = self.features[F["able_to_kick"]] > 0
        resolved = resolve(action, kickable)
        command, params = hfo_command(resolved, self.features)
        cycles = task.NOOP_HOLD_STEPS if resolved == A.NOOP else 1
        status, run, features = self.link.run(command, params, cycles)
        self.features = self._check(features)
        self.episode_steps += 1
        self.episode_cycles += run
        obs = self.observe()
        done = status != task.Status.IN_GAME
        truncated = (
            status == task.Status.OUT_OF_TIME
            and self.episode_cycles + TRIAL_START_CYCLES >= self.frames_per_trial
        )
        info = {
            "status": int(status),
            "hfo_features": self.features,
            "final_observation": obs,
            "final_observation_valid": not done,
            "action": resolved,
            "hfo_action": (command, params),
            "cycles": run,
            "episode_steps": self.episode_steps,
            "episode_cycles": self.episode_cycles,
        }
        if done:
            self.episode_steps = self.episode_cycles = 0
        return obs, REWARDS[status], done and not truncated, truncated, info

    def close(self):
        """Let the agent quit and its child process end."""
        self.link.close()


try:
    import gymnasium
except ImportError:  # the `gym` extra is optional
    gymnasium = None


def make_gym_env(hfo_env):
    """A Gymnasium `Env` over an `HFOEnv` (needs the `gym` extra)."""
    if gymnasium is None:
        raise ImportError("GymEnv needs gymnasium: pip install 'otlpp-jax[gym]'")
    return GymEnv(hfo_env)


if gymnasium is not None:

    class GymEnv(gymnasium.Env):
        """Gymnasium's API over `HFOEnv`. HFO starts trials itself: `reset` returns the current
        trial's observation, first playing NOOP to the end of a trial left unfinished."""

        metadata = {"render_modes": []}

        def __init__(self, env):
            self.env = env
            self.observation_space = gymnasium.spaces.Box(
                task.FEAT_INVALID, task.FEAT_MAX, (task.NUM_FEATURES,), np.float32
            )
            self.action_space = gymnasium.spaces.Discrete(task.NUM_ACTIONS)

        def reset(self, *, seed=None, options=None):
            super().reset(seed=seed)
            while self.env.episode_steps > 0:
                self.env.step(A.NOOP)
            return self.env.observe(), {"hfo_features": self.env.features}

        def step(self, action):
            return self.env.step(action)

        def close(self):
            self.env.close()
