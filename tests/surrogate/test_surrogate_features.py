"""HFO's high-level features: their range over play, and an independent NumPy re-implementation.

The reference below is written from LARG/HFO `src/highlevel_feature_extractor.cpp`
(`ExtractFeatures`) and `src/feature_extractor.cpp` (`calcLargestOpenAngle`, `splitAngles`,
`calcLargestGoalAngle`, `calcLargestTeammateAngle`), line by line and in float64, with a
Python list of open intervals as HFO keeps a std::vector. Angles are not wrapped, as in HFO.
"""

import math

import jax
import numpy as np
import pytest

from otlpp_jax import task
from surrogate import features

UNUM_FEATURES = (15, 18, 21)
HALF_LENGTH, HALF_WIDTH = task.PITCH_HALF_LENGTH, task.PITCH_HALF_WIDTH
KICKABLE_AREA = 0.3 + 0.7 + 0.085  # ServerParam::defaultKickableArea()
GOAL_HALF_WIDTH = 14.02 / 2


def _normalize(value, low, high):
    value = min(max(value, low), high)
    return (value - low) / (high - low) * 2.0 - 1.0


def _split_angles(open_angles, bottom, top):
    result = []
    for first, second in open_angles:
        if top < first or bottom > second:
            result.append((first, second))
        else:
            result.append((first, bottom))
            result.append((top, second))
    return result


def _largest_open_angle(me, ang_top, ang_bot, opponents, max_dist):
    open_angles = [(ang_bot, ang_top)]
    for opp in opponents:
        dx, dy = opp[0] - me[0], opp[1] - me[1]
        opp_angle, opp_dist = math.atan2(dy, dx), math.hypot(dx, dy)
        half_width = math.atan2(KICKABLE_AREA * 0.5, opp_dist)
        if opp_dist < max_dist:
            open_angles = _split_angles(open_angles, opp_angle - half_width, opp_angle + half_width)
    largest = 0.0
    for first, second in open_angles:
        if second - first > largest:
            largest = second - first
    return largest


def _angle_to(me, point):
    return math.atan2(point[1] - me[1], point[0] - me[0])


def _goal_angle(me, opponents):
    top = _angle_to(me, (HALF_LENGTH, GOAL_HALF_WIDTH))
    bot = _angle_to(me, (HALF_LENGTH, -GOAL_HALF_WIDTH))
    return _largest_open_angle(me, top, bot, opponents, 99999)


def _teammate_angle(me, mate, opponents):
    angle = _angle_to(me, mate)
    return _largest_open_angle(
        me, angle + math.pi / 4, angle - math.pi / 4, opponents, math.dist(me, mate)
    )


def reference_features(pos, body, ball, stamina, last_action_ok):
    """HFO's 24 features of the agent (player 0; teammate 1; opponents goalie 2, defender 3)."""
    me, mate, opponents = pos[0], pos[1], [pos[2], pos[3]]
    tol_x, tol_y = 0.1 * HALF_LENGTH, 0.1 * HALF_WIDTH
    max_r = math.sqrt(HALF_LENGTH**2 + (2 * HALF_WIDTH) ** 2)

    def x(v):
        return _normalize(v, -tol_x, HALF_LENGTH + tol_x)

    def y(v):
        return _normalize(v, -HALF_WIDTH - tol_y, HALF_WIDTH + tol_y)

    goal = (HALF_LENGTH, 0.0)
    closest = min(opponents, key=lambda o: math.dist(me, o))
    mate_closest = min(math.dist(mate, o) for o in opponents)
    by_distance = sorted(zip(opponents, (1, 2), strict=True), key=lambda o: math.dist(me, o[0]))
    out = [
        x(me[0]),
        y(me[1]),
        _normalize(body, -math.pi, math.pi),
        x(ball[0]),
        y(ball[1]),
        1.0 if math.dist(me, ball) <= KICKABLE_AREA else -1.0,
        _normalize(math.dist(me, goal), 0, max_r),
        _normalize(_angle_to(me, goal), -math.pi, math.pi),
        _normalize(_goal_angle(me, opponents), 0, math.pi),
        _normalize(math.dist(me, closest), 0, max_r),
        _normalize(_goal_angle(mate, opponents), 0, math.pi),
        _normalize(mate_closest, 0, max_r),
        _normalize(_teammate_angle(me, mate, opponents), 0, math.pi),
        x(mate[0]),
        y(mate[1]),
        7.0,
    ]
    for opp, unum in by_distance:
        out += [x(opp[0]), y(opp[1]), float(unum)]
    out += [1.0 if last_action_ok else -1.0, _normalize(stamina, 0.0, 8000.0)]
    return np.asarray(out)


def _random_configurations(rng, n):
    """Half uniform over HFO's normalisation box; half with the opponents placed on the lines
    from the agent to the goal and to the teammate, so that they split the open angles."""
    low = np.array([-0.1 * HALF_LENGTH - 2, -1.1 * HALF_WIDTH - 2])
    high = np.array([1.1 * HALF_LENGTH + 2, 1.1 * HALF_WIDTH + 2])
    pos = rng.uniform(low, high, (n, 4, 2))
    half = n // 2
    goal = np.array([HALF_LENGTH, 0.0]) + rng.uniform([-1, -8], [3, 8], (half, 2))
    me, mate = pos[:half, 0], pos[:half, 1]
    pos[:half, 2] = (
        me + rng.uniform(0.05, 1.0, (half, 1)) * (goal - me) + rng.normal(0, 0.5, (half, 2))
    )
    pos[:half, 3] = (
        me + rng.uniform(0.05, 1.2, (half, 1)) * (mate - me) + rng.normal(0, 0.5, (half, 2))
    )
    # Some teammates behind the agent (pass lines near +-pi) and agents close to the ball.
    ball = rng.uniform(low, high, (n, 2))
    ball[::3] = pos[::3, 0] + rng.uniform(-1.2, 1.2, (len(ball[::3]), 2))
    body = rng.uniform(-np.pi, np.pi, (n, 4))
    stamina = rng.uniform(-100.0, 8100.0, (n, 4))
    ok = rng.random(n) < 0.5
    cast = lambda a: a.astype(np.float32)  # noqa: E731
    return cast(pos), cast(body), cast(ball), cast(stamina), ok


def _near_branch_cut(pos):
    """Configurations where an angle lies within 1e-3 of +-pi (float32 may flip its sign)."""
    p = pos.astype(np.float64)
    vectors = [
        p[:, 1] - p[:, 0],
        np.array([HALF_LENGTH, 0.0]) - p[:, 0],
        *(p[:, j] - p[:, i] for i in (0, 1) for j in (2, 3)),
        *(np.array([HALF_LENGTH, s * GOAL_HALF_WIDTH]) - p[:, i] for i in (0, 1) for s in (-1, 1)),
    ]
    angles = np.stack([np.arctan2(v[:, 1], v[:, 0]) for v in vectors], axis=1)
    return np.any(np.pi - np.abs(angles) < 1e-3, axis=1)


@pytest.fixture(scope="module")
def configurations():
    """Surrogate features, reference features, and the reference's open angles (8, 10, 12)
    with no opponents at all, on random configurations."""
    pos, body, ball, stamina, ok = _random_configurations(np.random.default_rng(0), 1500)
    got = np.asarray(jax.jit(jax.vmap(features.hfo_features))(pos, body, ball, stamina, ok))
    p64 = pos.astype(np.float64)
    want = np.stack(
        [
            reference_features(p64[i], body[i, 0], ball[i], stamina[i, 0], ok[i])
            for i in range(len(pos))
        ]
    )
    unblocked = np.array(
        [
            [_goal_angle(p[0], []), _goal_angle(p[1], []), _teammate_angle(p[0], p[1], [])]
            for p in p64
        ]
    )
    keep = ~_near_branch_cut(pos)
    return got[keep], want[keep], unblocked[keep]


def test_reference_open_angle_by_hand():
    """The NumPy reference itself: from 10 m out, the goal subtends 2 atan(7.01 / 10); a
    defender on the line blocks its share; a teammate's pass line is 90 degrees wide."""
    me = (HALF_LENGTH - 10.0, 0.0)
    far = [(0.0, 30.0), (0.0, -30.0)]
    np.testing.assert_allclose(_goal_angle(me, far), 2 * math.atan(GOAL_HALF_WIDTH / 10.0))
    blocker = [(HALF_LENGTH - 5.0, 0.0), (0.0, -30.0)]
    blocked = math.atan(GOAL_HALF_WIDTH / 10.0) - math.atan2(KICKABLE_AREA / 2, 5.0)
    np.testing.assert_allclose(_goal_angle(me, blocker), blocked)
    np.testing.assert_allclose(_teammate_angle(me, (HALF_LENGTH - 20.0, 0.0), far), math.pi / 2)
    # An opponent beyond the teammate does not block the pass.
    beyond = [(HALF_LENGTH - 25.0, 0.0), (0.0, -30.0)]
    np.testing.assert_allclose(_teammate_angle(me, (HALF_LENGTH - 20.0, 0.0), beyond), math.pi / 2)


def test_features_match_the_numpy_reference(configurations):
    got, want, _ = configurations
    assert len(got) > 1400
    bad = np.abs(got - want) > 1e-4
    rows, cols = np.nonzero(bad)
    assert not bad.any(), [
        (task.FEATURE_NAMES[c], float(got[r, c]), float(want[r, c]))
        for r, c in zip(rows[:10], cols[:10], strict=True)
    ]


def test_open_angles_are_exercised(configurations):
    """The comparison covers angles the opponents split or close, not only open ones."""
    _, want, unblocked = configurations
    for column, index in enumerate((8, 10, 12)):
        angle = (want[:, index] + 1.0) / 2.0 * np.pi
        blocked = angle < unblocked[:, column] - 1e-6
        closed = angle < 1e-6
        name = task.FEATURE_NAMES[index]
        assert blocked.mean() > 0.1 and (~blocked).mean() > 0.1, (name, blocked.mean())
        assert 0.0 < closed.mean() < 0.5 or index == 12, (name, closed.mean())


def _out_of_range(hfo, tolerance):
    """(feature name, value) of every normalised feature outside [-1, 1] by more than
    `tolerance` that is not FEAT_INVALID, after checking the raw uniform numbers."""
    hfo = hfo.reshape(-1, task.NUM_HFO_FEATURES)
    assert (hfo[:, 15] == 7).all()
    assert np.isin(hfo[:, 18], (1, 2)).all() and np.isin(hfo[:, 21], (1, 2)).all()
    assert (hfo[:, 18] != hfo[:, 21]).all()
    normalised = np.setdiff1d(np.arange(task.NUM_HFO_FEATURES), UNUM_FEATURES)
    values = hfo[:, normalised]
    bad = (np.abs(values) > 1.0 + tolerance) & (values != task.FEAT_INVALID)
    return [(task.FEATURE_NAMES[normalised[c]], float(values[r, c])) for r, c in np.argwhere(bad)]


def test_features_stay_in_range_over_random_play(sim):
    """Within float32 rounding of HFO's normalisation (see the exact test below)."""
    for seed, policy, *steps in ((2, "uniform", 150), (0, "scripted")):
        run = sim.rollout(seed, policy, *steps)
        bad = _out_of_range(run["hfo"], tolerance=1e-6)
        assert not bad, bad[:5]
        obs = np.concatenate([run["obs"].reshape(-1, task.NUM_FEATURES), run["initial"]["obs"]])
        assert ((np.abs(obs) <= 1.0 + 1e-6) | (obs == task.FEAT_INVALID)).all()
        # The agent does get the ball now and then.
        kick = run["hfo"][..., task.FEATURE_INDEX["able_to_kick"]]
        assert (kick == 1.0).mean() > 0.005, policy
        if policy == "uniform":
            # Random play moves every feature (a frozen one would pass the range check).
            values = run["hfo"].reshape(-1, task.NUM_HFO_FEATURES)
            moving = np.std(values, axis=0) > 1e-3
            assert moving[np.setdiff1d(np.arange(task.NUM_HFO_FEATURES), UNUM_FEATURES)].all()


def test_features_stay_in_range_exactly(sim):
    bad = _out_of_range(sim.rollout(2, "uniform", 150)["hfo"], tolerance=0.0)
    assert not bad, sorted(set(bad))[:5]


def test_observation_is_the_papers_selection(sim):
    run = sim.rollout(0, "scripted")
    np.testing.assert_array_equal(run["final_obs"], run["hfo"][..., list(task.SELECTED_FEATURES)])
