"""HFO's DRIBBLE (`controllers.short_dribble_courses`, `can_shoot_from`, `short_dribble`)
against plain-loop ports of agent2d's ShortDribbleGenerator, FieldAnalyzer::can_shoot_from
and checkOpponent with SampleFieldEvaluator (`agent2d_port`), case by case."""

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from agent2d_port import can_shoot_from, short_dribble_courses, trap_is_safe

from surrogate import controllers

CASES = 400
GOALIE = np.array([True, False])


def _polar(radius, angle):
    return radius[..., None] * np.stack([np.cos(angle), np.sin(angle)], -1)


@pytest.fixture(scope="module")
def cases():
    """Dribblers over the offense half (some short of x 16, where agent2d dribbles forward
    only), running or not, the ball anywhere in reach, a goalie and a defender 1 to 12 m
    away; the surrogate's courses and choices for all of them."""
    rng = np.random.default_rng(11)
    pos = np.stack([rng.uniform(0.0, 51.0, CASES), rng.uniform(-32.0, 32.0, CASES)], -1)
    body = rng.uniform(-np.pi, np.pi, CASES)
    vel = _polar(rng.uniform(0.0, 1.0, CASES), rng.uniform(-np.pi, np.pi, CASES))
    ball = pos + _polar(rng.uniform(0.4, 1.05, CASES), rng.uniform(-np.pi, np.pi, CASES))
    ball_vel = rng.normal(0.0, 0.2, (CASES, 2))
    opp_pos = pos[:, None] + _polar(
        rng.uniform(1.0, 12.0, (CASES, 2)), rng.uniform(-np.pi, np.pi, (CASES, 2))
    )
    opp_vel = _polar(rng.uniform(0.0, 0.6, (CASES, 2)), rng.uniform(-np.pi, np.pi, (CASES, 2)))
    opp_body = rng.uniform(-np.pi, np.pi, (CASES, 2))
    inputs = (pos, vel, body, ball, ball_vel, opp_pos, opp_vel, opp_body)

    def answer(pos, vel, body, ball, ball_vel, opp_pos, opp_vel, opp_body):
        opponents = (opp_pos, opp_vel, opp_body)
        courses = controllers.short_dribble_courses(pos, vel, body, ball, ball_vel)
        deficit = controllers.trap_deficit(
            (pos, vel, body), ball, courses[0], courses[2], opponents, 0.0
        )
        kick, dribbles = controllers.short_dribble((pos, vel, body), ball, ball_vel, opponents, 0.0)
        return courses, kick, dribbles, deficit

    out = jax.jit(jax.vmap(answer))(*(jnp.asarray(a, jnp.float32) for a in inputs))
    return inputs, jax.tree.map(np.asarray, out)


def _port_courses(inputs, i):
    pos, vel, body, ball, ball_vel, *_ = (a[i] for a in inputs)
    return short_dribble_courses(pos, vel, math.degrees(body), ball, ball_vel)


def test_courses_are_shortdribblegenerator_s(cases):
    """The same trap points, first ball velocities and steps, course for course."""
    inputs, ((traps, first_vel, steps, feasible), *_) = cases
    wrong = []
    for i in range(CASES):
        want = _port_courses(inputs, i)
        kept = feasible[i]
        got = list(zip(traps[i][kept], first_vel[i][kept], steps[i][kept], strict=True))
        matched = len(want) == len(got) and all(
            np.allclose(w[0], g[0], atol=1e-3)
            and np.allclose(w[1], g[1], atol=1e-3)
            and w[2] == g[2]
            for w, g in zip(sorted(want, key=_order), sorted(got, key=_order), strict=True)
        )
        if not matched:
            wrong.append(i)
    counts = feasible.sum(axis=(1, 2))
    assert counts.min() < 20 and counts.max() >= 30  # few and many courses are tested
    assert len(wrong) <= CASES // 200, wrong[:10]


def _order(course):
    return (round(float(course[0][0]), 2), round(float(course[0][1]), 2))


def test_can_shoot_from_is_field_analyzer_s():
    rng = np.random.default_rng(12)
    n = 2000
    point = np.stack([rng.uniform(34.0, 52.0, n), rng.uniform(-18.0, 18.0, n)], -1)
    opp_pos = point[:, None] + _polar(
        rng.uniform(0.5, 15.0, (n, 2)), rng.uniform(-np.pi / 2, np.pi / 2, (n, 2))
    )
    opp_vel = _polar(rng.uniform(0.0, 0.5, (n, 2)), rng.uniform(-np.pi, np.pi, (n, 2)))
    got = np.asarray(
        jax.jit(jax.vmap(controllers.can_shoot_from, in_axes=(0, 0, 0, None)))(
            *(jnp.asarray(a, jnp.float32) for a in (point, opp_pos, opp_vel)), jnp.asarray(GOALIE)
        )
    )
    want = np.array(
        [
            can_shoot_from(point[i], list(zip(opp_pos[i], opp_vel[i], strict=True)), GOALIE)
            for i in range(n)
        ]
    )
    assert 0.2 < want.mean() < 0.8  # both answers are tested
    assert np.mean(got == want) >= 0.995, np.flatnonzero(got != want)[:10]


def _value(ball, holder, opponents):
    x = ball[0] + max(0.0, 40.0 - math.dist(ball, (52.5, 0.0)))
    return x + 1.5e6 * can_shoot_from(holder, opponents, GOALIE)


def test_dribbles_where_the_action_chain_would(cases):
    """The chain's choice: the safe course of highest value when it beats holding the ball,
    kicked for its trap. Where checkOpponent's answer differs for some course (the surrogate
    counts an opponent's dashes in continuous time, `dash_steps`; test_agent2d_checks covers
    it), the choice may too; nowhere else."""
    inputs, ((traps, *_), kick, dribbles, deficit) = cases
    pos, vel, body, ball, ball_vel, opp_pos, opp_vel, opp_body = inputs
    wrong, boundary = [], []
    for i in range(CASES):
        moving = list(zip(opp_pos[i], opp_vel[i], strict=True))
        opponents = (opp_pos[i], opp_vel[i], opp_body[i])
        best, best_value, differs = None, _value(ball[i], pos[i], moving), False
        for trap, first_vel, step in _port_courses(inputs, i):
            safe = trap_is_safe(ball[i], trap, pos[i], step, opponents)
            nearest = np.argmin(np.linalg.norm(traps[i] - trap, axis=-1))
            differs |= safe != (deficit[i].reshape(-1)[nearest] < 0.0)
            if not safe:
                continue
            value = _value(trap, trap, moving)
            if value > best_value:
                best, best_value = first_vel, value
        if (best is not None) != bool(dribbles[i]) or (
            best is not None and not np.allclose(best, kick[i], atol=1e-3)
        ):
            (boundary if differs else wrong).append(i)
    assert 0.3 < dribbles.mean() < 0.95  # holds and dribbles are tested
    assert not wrong, wrong[:10]
    assert len(boundary) <= CASES // 40, boundary[:10]
