"""DRIBBLE_TO's dodge (`controllers.dodges`, `avoid_angle`, `dodge_target`) against a plain
loop port of Body_Dribble2008's isDodgeSituation, getAvoidAngle and doDodge (`agent2d_port`),
case by case on random dribblers and defenders around the penalty area."""

import math
from collections import Counter

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from agent2d_port import avoid_angle, dodge_target, is_dodge_situation

from otlpp_jax import task
from surrogate import controllers

CASES = 1500
GOAL = np.array(task.GOAL_CENTRE)


@pytest.fixture(scope="module")
def cases():
    """Dribblers across the attacking third, two defenders each within 7 m of the dribbler
    (every rule of the dodge gets cases), and the surrogate's answers for all of them."""
    rng = np.random.default_rng(3)
    pos = np.stack([rng.uniform(25.0, 52.0, CASES), rng.uniform(-33.0, 33.0, CASES)], -1)
    body = rng.uniform(-np.pi, np.pi, CASES)
    radius = rng.uniform(0.3, 7.0, (CASES, 2))
    bearing = rng.uniform(-np.pi, np.pi, (CASES, 2))
    opponents = pos[:, None] + radius[..., None] * np.stack([np.cos(bearing), np.sin(bearing)], -1)
    answer = jax.jit(
        jax.vmap(
            lambda p, b, o: (
                controllers.dodges(p, jnp.asarray(GOAL), o),
                controllers.avoid_angle(p, b, controllers.physics.heading(GOAL - p), o),
                *controllers.dodge_target(p, b, jnp.asarray(GOAL), o),
            )
        )
    )(*(jnp.asarray(a, jnp.float32) for a in (pos, body, opponents)))
    return pos, body, opponents, [np.asarray(a) for a in answer]


def _near(angle, reference_degrees):
    return abs((math.degrees(angle) - reference_degrees + 180.0) % 360.0 - 180.0) < 0.05


def test_dodges_when_agent2d_does(cases):
    pos, _, opponents, (dodge, *_) = cases
    want = np.array([is_dodge_situation(p, GOAL, o) for p, o in zip(pos, opponents, strict=True)])
    assert 0.2 < want.mean() < 0.95  # both answers are tested
    assert np.mean(dodge == want) >= 0.995, np.flatnonzero(dodge != want)[:10]


def test_avoid_angle_is_agent2d_s_under_each_rule(cases):
    pos, body, opponents, (_, angle, *_) = cases
    rules = Counter()
    wrong = []
    for i in range(CASES):
        reference, rule = avoid_angle(
            pos[i],
            math.degrees(body[i]),
            math.degrees(math.atan2(*(GOAL - pos[i])[::-1])),
            opponents[i],
        )
        rules[rule] += 1
        if not _near(angle[i], reference):
            wrong.append((i, rule))
    assert min(rules[r] for r in ("body", "search", "congestion")) >= 10, rules
    assert len(wrong) <= CASES // 200, wrong[:10]


def test_dodge_target_and_avoid_kick_are_agent2d_s(cases):
    pos, body, opponents, (_, _, target, avoid_kicks, _) = cases
    far = 0
    kicks = 0
    for i in range(CASES):
        want, emergency = dodge_target(pos[i], math.degrees(body[i]), GOAL, opponents[i])
        far += np.linalg.norm(target[i] - want) > 1e-3
        kicks += emergency
        far += bool(avoid_kicks[i]) != emergency
        assert np.all(np.abs(target[i]) <= [task.PITCH_HALF_LENGTH, task.PITCH_HALF_WIDTH])
    assert kicks >= 10
    assert far <= CASES // 100, far
