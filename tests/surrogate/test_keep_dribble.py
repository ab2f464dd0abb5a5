"""DRIBBLE_TO's kick search (`controllers.keep_dribble_kick`) against a plain-loop port of
Body_Dribble2008::doKickDashesWithBall (`agent2d_port.keep_dribble_kick`), case by case on
random dribblers, balls and defenders across the attacking half."""

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from agent2d_port import keep_dribble_kick, keep_dribble_solutions

from surrogate import controllers

CASES = 400
GOALIE = np.array([True, False])


@pytest.fixture(scope="module")
def cases():
    """Dribblers running (or not) with the ball anywhere in reach, a goalie and a defender 1
    to 9 m away, and the surrogate's answers for all of them."""
    rng = np.random.default_rng(5)
    pos = np.stack([rng.uniform(20.0, 51.0, CASES), rng.uniform(-32.0, 32.0, CASES)], -1)
    body = rng.uniform(-np.pi, np.pi, CASES)
    running = (rng.uniform(size=CASES) < 0.8)[:, None]
    vel = (
        running * rng.uniform(0.0, 1.0, CASES)[:, None] * np.stack([np.cos(body), np.sin(body)], -1)
    )
    reach, bearing = rng.uniform(0.4, 1.05, CASES), rng.uniform(-np.pi, np.pi, CASES)
    ball = pos + reach[:, None] * np.stack([np.cos(bearing), np.sin(bearing)], -1)
    ball_vel = rng.normal(0.0, 0.3, (CASES, 2))
    radius, bearing = rng.uniform(1.0, 9.0, (CASES, 2)), rng.uniform(-np.pi, np.pi, (CASES, 2))
    opponents = pos[:, None] + radius[..., None] * np.stack([np.cos(bearing), np.sin(bearing)], -1)
    inputs = (pos, vel, body, ball, ball_vel, opponents)
    found, kick = jax.jit(
        jax.vmap(lambda *x: controllers.keep_dribble_kick(*x, jnp.asarray(GOALIE)))
    )(*(jnp.asarray(a, jnp.float32) for a in inputs))
    return inputs, np.asarray(found), np.asarray(kick)


@pytest.fixture(scope="module")
def solutions(cases):
    inputs, _, _ = cases
    return [
        keep_dribble_solutions(p, v, math.degrees(b), x, xv, o, GOALIE)
        for p, v, b, x, xv, o in zip(*inputs, strict=True)
    ]


def test_finds_a_kick_when_agent2d_does(cases, solutions):
    _, found, _ = cases
    assert 0.5 < found.mean() < 0.95  # both answers are tested
    assert [bool(s) for s in solutions] == found.tolist()


def test_kicks_as_agent2d_does(cases, solutions):
    """The port's kick, or one KeepDribbleCmp cannot tell from it by a centimetre (same
    dashes, and the distance or forward travel it compares within 0.01 m: float32 ties)."""
    _, found, kick = cases
    same = 0
    for i in np.flatnonzero(found):
        best = keep_dribble_kick(solutions[i])
        if np.linalg.norm(best[3] - kick[i]) < 0.02:
            same += 1
            continue
        picked = [s for s in solutions[i] if np.linalg.norm(s[3] - kick[i]) < 0.02]
        assert picked, (i, best, kick[i])
        dashes, distance, forward, _ = picked[0]
        compared = (forward, best[2]) if min(distance, best[1]) > 5.0 else (distance, best[1])
        assert dashes == best[0] and abs(compared[0] - compared[1]) < 0.01, (i, best, picked)
    assert same >= 0.95 * found.sum(), (same, found.sum())


def test_kick_keeps_the_ball_in_reach(cases):
    """The kick is one the kicker can make: within the ball's top speed and the kick's power."""
    (pos, _, body, ball, ball_vel, _), found, kick = cases
    power = np.asarray(controllers.physics.kick_accel(pos, body, ball))
    assert np.all(np.linalg.norm(kick[found], axis=-1) <= 3.0 + 1e-5)
    assert np.all(np.linalg.norm(kick - ball_vel, axis=-1)[found] <= power[found] + 1e-5)
