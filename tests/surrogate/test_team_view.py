"""The team-view statistics (`surrogate.team_view`) against a plain loop over transitions, and
`calibration.play` (vmapped, several episodes per env) against a Python loop over the shared
jitted step."""

import math

import jax
import jax.numpy as jnp
import numpy as np

from otlpp_jax import task
from surrogate import calibration, team_view

S = {name: i for i, name in enumerate(task.SELECTED_FEATURE_NAMES)}


def _metres(state, name):
    x = (state[S[f"{name}_x"]] + 1) / 2 * (task.X_RANGE[1] - task.X_RANGE[0]) + task.X_RANGE[0]
    y = (state[S[f"{name}_y"]] + 1) / 2 * (task.Y_RANGE[1] - task.Y_RANGE[0]) + task.Y_RANGE[0]
    return x, y


def reference_sums(states, next_states):
    """The sums, one transition at a time in plain Python floats."""
    width = 1 + 2 * len(team_view.MOVES)
    moves = [[0.0] * width for _ in team_view.CONTEXTS]
    features = [0.0] * task.NUM_FEATURES
    squares = [0.0] * task.NUM_FEATURES
    size = team_view.FORMATION_VARIABLES
    moments = [[0.0] * size for _ in range(size)]
    for state, next_state in zip(states, next_states, strict=True):
        (mx, my), (bx, by) = _metres(state, "self"), _metres(state, "ball")
        (tx, ty), (nx, ny) = _metres(state, "teammate"), _metres(next_state, "teammate")
        dx, dy = nx - tx, ny - ty
        ball_distance = math.hypot(bx - tx, by - ty)
        if math.hypot(bx - mx, by - my) <= task.KICKABLE_AREA:
            context = 0
        elif ball_distance < 2.0:
            context = 1
        elif ball_distance < 10.0:
            context = 2
        else:
            context = 3
        toward_ball = (dx * (bx - tx) + dy * (by - ty)) / max(ball_distance, 1e-6)
        values = (toward_ball, dx, math.hypot(dx, dy))
        row = moves[context]
        row[0] += 1
        for i, v in enumerate(values):
            row[1 + i] += v
            row[1 + len(values) + i] += v * v
        for f in range(task.NUM_FEATURES):
            features[f] += float(state[f])
            squares[f] += float(state[f]) ** 2
        if ball_distance >= 2.0:
            z = (1.0, bx, by, mx, my, tx, ty)
            for i in range(size):
                for j in range(size):
                    moments[i][j] += z[i] * z[j]
    flat_moments = [v for row in moments for v in row]
    return np.array([v for row in moves for v in row] + features + squares + flat_moments)


def in_trial_pairs(sim, seed=5, steps=120):
    """(state, next state) of every in-trial transition of a shared rollout."""
    run = sim.rollout(seed, "scripted", steps)
    obs = np.concatenate([run["initial"]["obs"][None], run["obs"]])
    nxt = run["hfo"][..., list(task.SELECTED_FEATURES)]
    valid = run["status"] == task.Status.IN_GAME
    return obs[:-1][valid], nxt[valid]


def test_sums_equal_a_plain_loop(sim):
    states, next_states = in_trial_pairs(sim)
    assert len(states) > 1000
    picked = np.random.default_rng(0).choice(len(states), 600, replace=False)
    states, next_states = states[picked], next_states[picked]
    expected = reference_sums(states, next_states)
    valid = np.ones(len(states), bool)
    got = np.asarray(team_view.sums(states, next_states, valid), np.float64)
    np.testing.assert_allclose(got, expected, rtol=2e-4, atol=2e-2)
    # Every context occurs in real play, so each block of the check means something.
    assert np.all(expected[:: 1 + 2 * len(team_view.MOVES)][: len(team_view.CONTEXTS)] > 10)
    # The bridge's per-episode path pads to one shape; chunks longer than it pool exactly.
    long = np.concatenate([states] * 2)
    np.testing.assert_allclose(
        team_view.episode_sums(long, np.concatenate([next_states] * 2)), 2 * got, rtol=1e-4
    )


def test_summarize_gives_shares_means_and_sds():
    rng = np.random.default_rng(1)
    states = rng.uniform(-1, 1, (500, task.NUM_FEATURES)).astype(np.float32)
    next_states = np.clip(states + rng.normal(0, 0.05, states.shape), -1, 1).astype(np.float32)
    summary = team_view.summarize(reference_sums(states, next_states))
    assert summary["transitions"] == 500
    assert math.isclose(sum(c["share"] for c in summary["contexts"].values()), 1.0)
    mean = states.mean(axis=0)
    sd = states.std(axis=0)
    for name, i in S.items():
        assert math.isclose(summary["features"][name]["mean"], mean[i], abs_tol=1e-5)
        assert math.isclose(summary["features"][name]["sd"], sd[i], rel_tol=1e-4)


def test_play_equals_a_python_loop(sim):
    """`calibration.play`'s first two episodes of each env: the same outcome counts, lengths
    and team-view sums as stepping the shared jitted step by hand with play's keys."""
    key, per_env = jax.random.key(11), 2
    params = sim.mixed_params()
    ids = jnp.arange(sim.BATCH)
    totals = calibration.play(
        key, sim.env(), params, calibration.POLICIES["scripted"], ids, per_env
    )
    counts, cycles, steps, view, actions_taken, zones = (
        np.asarray(totals[name])
        for name in ("outcomes", "cycles", "steps", "team_view", "actions", "end_zones")
    )
    reset_key, step_key = jax.random.split(key)
    fold = jax.vmap(jax.random.fold_in, in_axes=(None, 0))
    obs, state = sim.reset_batch()(fold(reset_key, ids), params)
    index = jnp.int32(sim.POLICY_NAMES.index("scripted"))
    ends = np.array(list(calibration.OUTCOMES.values()))
    rows = np.arange(sim.BATCH)
    done = np.zeros(sim.BATCH, int)
    want_counts, want_zones = np.zeros_like(counts), np.zeros_like(zones)
    want_cycles, want_steps = np.zeros(sim.BATCH, int), np.zeros(sim.BATCH, int)
    want_actions = np.zeros_like(actions_taken)
    states, next_states, owner = [], [], []
    t = 0
    while (done < per_env).any():
        keys = jax.vmap(jax.random.split)(fold(jax.random.fold_in(step_key, t), ids))
        actions = sim.policy_batch()(index, keys[:, 0], state)
        new_obs, state, _, _, _, info = sim.step_batch()(keys[:, 1], state, actions, params)
        status, before = np.asarray(info["status"]), np.asarray(obs)
        counting = done < per_env
        want_actions[rows[counting], np.asarray(actions)[counting]] += 1
        playing = counting & (status == task.Status.IN_GAME)
        states.append(before[playing])
        next_states.append(
            np.asarray(info["hfo_features"])[playing][:, list(task.SELECTED_FEATURES)]
        )
        owner.append(rows[playing])
        ended = counting & (status != task.Status.IN_GAME)
        outcome = np.argmax(status[ended, None] == ends, axis=1)
        zone = np.searchsorted(
            calibration.END_ZONE_EDGES, task.unnormalize(before[ended, 3], *task.X_RANGE)
        )
        want_counts[rows[ended], outcome] += 1
        want_zones[rows[ended], outcome, zone] += 1
        want_cycles[ended] += np.asarray(info["episode_cycles"])[ended]
        want_steps[ended] += np.asarray(info["episode_steps"])[ended]
        done += ended
        obs, t = new_obs, t + 1
    states, next_states = np.concatenate(states), np.concatenate(next_states)
    np.testing.assert_array_equal(counts, want_counts)
    np.testing.assert_array_equal(cycles, want_cycles)
    np.testing.assert_array_equal(steps, want_steps)
    np.testing.assert_array_equal(actions_taken, want_actions)
    np.testing.assert_array_equal(zones, want_zones)
    owner = np.concatenate(owner)
    for i in (0, sim.BATCH // 2, sim.BATCH - 1):
        mine = owner == i
        expected = team_view.sums(states[mine], next_states[mine], np.ones(mine.sum(), bool))
        np.testing.assert_allclose(view[i], expected, rtol=1e-4, atol=1e-3)


def test_formation_is_the_least_squares_fit_of_the_teammate_on_ball_and_agent():
    """`summarize`'s formation against numpy's lstsq over the same transitions, on states
    whose teammate stands at a known linear function of the ball and the agent, plus noise."""
    rng = np.random.default_rng(2)
    states = rng.uniform(-0.9, 0.9, (800, task.NUM_FEATURES)).astype(np.float32)
    metres = {name: np.array(_metres(states.T, name)) for name in ("self", "ball")}
    coefficients = np.array([[5.0, 0.35, 0.0, 0.2, 0.1], [2.0, -0.3, 0.6, 0.0, -0.1]])
    inputs = np.column_stack([np.ones(len(states)), metres["ball"].T, metres["self"].T])
    mate = inputs @ coefficients.T + rng.normal(0, 1.0, (len(states), 2))
    for axis, (index, span) in enumerate(
        [(S["teammate_x"], task.X_RANGE), (S["teammate_y"], task.Y_RANGE)]
    ):
        states[:, index] = 2 * (mate[:, axis] - span[0]) / (span[1] - span[0]) - 1
    states = states.astype(np.float32)
    got = team_view.summarize(reference_sums(states, states))["formation"]
    away = np.hypot(*(np.array(_metres(states.T, "teammate")) - metres["ball"])) >= 2.0
    want, *_ = np.linalg.lstsq(inputs[away], mate[away], rcond=None)
    assert got["transitions"] == away.sum() > 700
    for axis, column in zip(("x", "y"), want.T, strict=True):
        np.testing.assert_allclose(
            [got[axis][name] for name in team_view.FORMATION_INPUTS], column, rtol=1e-3, atol=1e-3
        )
        assert 0.8 < got[axis]["residual_sd"] < 1.2
    np.testing.assert_allclose(want.T, coefficients, atol=0.15)
