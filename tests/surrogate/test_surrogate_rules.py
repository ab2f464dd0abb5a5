"""Episode ends and field geometry: the referee itself, then constructed states via the env."""

import chex
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from otlpp_jax import task
from surrogate import env as env_module
from surrogate import rules

S = task.Status
A = task.Action
LINE = task.PITCH_HALF_LENGTH


class GeometryTest(chex.TestCase):
    """`rules.crossed_goal_line` and `rules.in_play_area` against HFO's field."""

    @chex.variants(with_jit=True, without_jit=True)
    def test_goal_only_inside_the_mouth(self):
        ys = np.linspace(-12.0, 12.0, 241, dtype=np.float32)
        old = np.stack([np.full_like(ys, LINE - 1.0), ys], -1)
        new = np.stack([np.full_like(ys, LINE + 1.0), ys], -1)
        goal = np.asarray(self.variant(jax.vmap(rules.crossed_goal_line))(old, new))
        inside = np.abs(ys) <= task.GOAL_HALF_WIDTH
        outside = np.abs(ys) > task.GOAL_HALF_WIDTH + 2 * rules.GOAL_POST_RADIUS
        assert goal[inside].all(), ys[inside & ~goal]
        assert not goal[outside].any(), ys[outside & goal]
        assert inside.sum() > 100 and outside.sum() > 90

    @chex.variants(with_jit=True, without_jit=True)
    def test_goal_needs_a_crossing(self):
        cases = [
            # (old, new, goal?)
            ((LINE - 2.0, 0.0), (LINE - 0.5, 0.0), False),  # short of the line
            ((LINE + 0.5, 0.0), (LINE + 2.0, 0.0), False),  # already behind it
            ((LINE + 2.0, 0.0), (LINE - 1.0, 0.0), False),  # coming back out
            ((LINE - 3.0, -9.0), (LINE + 3.0, 9.0), True),  # diagonal through the centre
            ((LINE - 1.0, 6.0), (LINE + 1.0, 10.0), False),  # crosses the line at y = 8
            ((LINE - 1.0, 10.0), (LINE + 1.0, 4.0), True),  # crosses it at y = 7 (inside)
            ((LINE - 1.0, -10.0), (LINE + 1.0, -4.0), True),
        ]
        old, new, want = (np.asarray(c, np.float32) for c in zip(*cases, strict=True))
        got = np.asarray(self.variant(jax.vmap(rules.crossed_goal_line))(old, new))
        np.testing.assert_array_equal(got, want.astype(bool))

    @chex.variants(with_jit=True, without_jit=True)
    def test_play_area_edges(self):
        eps = 0.01
        half_w = task.PITCH_HALF_WIDTH
        cases = [
            ((0.0, 0.0), True),
            ((-eps, 0.0), False),  # back over the halfway line
            ((LINE, 20.0), True),
            ((LINE + eps, 20.0), False),  # over the goal line, outside the mouth
            ((LINE + eps, 0.0), False),  # behind the goal line is out of the area too
            ((30.0, half_w), True),
            ((30.0, half_w + eps), False),  # left touchline
            ((30.0, -half_w), True),
            ((30.0, -half_w - eps), False),  # right touchline
            ((-eps, half_w + eps), False),  # corner
        ]
        balls, want = (np.asarray(c, np.float32) for c in zip(*cases, strict=True))
        got = np.asarray(self.variant(jax.vmap(rules.in_play_area))(balls))
        np.testing.assert_array_equal(got, want.astype(bool))

    @chex.variants(with_jit=True, without_jit=True)
    def test_referee_statuses(self):
        far = np.asarray([(5.0, -30.0), (5.0, 30.0), (20.0, -30.0), (20.0, 30.0)], np.float32)
        near_defender = far.copy()
        near_defender[3] = (30.0, 0.5)
        near_goalie = far.copy()
        near_goalie[2] = (50.0, 1.0)  # inside the catch area, in the penalty box
        far_goalie = far.copy()
        far_goalie[2] = (30.0, 0.5)  # within kickable distance, outside the penalty box
        contested = near_defender.copy()
        contested[0] = (29.5, -0.3)  # the agent at the ball too
        contested_goalie = far_goalie.copy()
        contested_goalie[0] = (29.5, -0.3)
        catching_goalie = far.copy()
        catching_goalie[2] = (50.0, 1.2)  # beyond kickable distance, inside the catch area
        cases = [
            # old ball, new ball, positions, take_time, untouched, cycle -> status, take_time
            ((52.0, 0.0), (53.0, 0.0), far, 0, 0, 10, S.GOAL, 0),
            # HFORef judges the ball out where it was last cycle: out the cycle after it left.
            ((52.0, 7.5), (53.0, 7.5), far, 0, 0, 10, S.IN_GAME, 0),  # past the post
            ((53.0, 7.5), (53.9, 7.5), far, 0, 0, 10, S.OUT_OF_BOUNDS, 0),
            ((53.0, -7.5), (53.9, -7.5), far, 0, 0, 10, S.OUT_OF_BOUNDS, 0),
            ((-0.5, 0.0), (-1.4, 0.0), far, 0, 0, 10, S.OUT_OF_BOUNDS, 0),
            ((30.0, 34.5), (30.0, 35.0), far, 0, 0, 10, S.OUT_OF_BOUNDS, 0),
            ((30.0, -34.5), (30.0, -35.0), far, 0, 0, 10, S.OUT_OF_BOUNDS, 0),
            # Just over the line between the posts (within the ball's size): not yet a goal,
            # not out; the next cycle it crosses the line by the ball's size and scores.
            ((52.0, 0.0), (52.55, 0.0), far, 0, 0, 10, S.IN_GAME, 0),
            ((52.55, 0.0), (53.4, 0.0), far, 0, 0, 10, S.GOAL, 0),
            # From behind the line wide of the posts, crossing "inside" is no goal.
            ((52.55, 7.5), (53.4, 6.0), far, 0, 0, 10, S.OUT_OF_BOUNDS, 0),
            ((30.0, 0.0), (30.0, 0.0), near_defender, 0, 0, 10, S.IN_GAME, 1),
            ((30.0, 0.0), (30.0, 0.0), near_defender, 1, 0, 10, S.CAPTURED_BY_DEFENSE, 2),
            # HFORef: an attacker at the ball resets the defence's possession...
            ((30.0, 0.0), (30.0, 0.0), contested, 1, 0, 10, S.IN_GAME, 0),
            # ...but not the goalie's, which ends the trial at once.
            ((30.0, 0.0), (30.0, 0.0), contested_goalie, 0, 0, 10, S.CAPTURED_BY_DEFENSE, 0),
            ((50.0, 0.0), (50.0, 0.0), near_goalie, 0, 0, 10, S.CAPTURED_BY_DEFENSE, 1),
            # HFORef::analyse: the goalie within kickable distance ends the trial anywhere.
            ((30.0, 0.0), (30.0, 0.0), far_goalie, 0, 0, 10, S.CAPTURED_BY_DEFENSE, 1),
            ((30.0, 0.0), (30.0, 0.0), far, 1, 0, 10, S.IN_GAME, 1),  # no one near: kept
            ((30.0, 0.0), (30.0, 0.0), far, 0, 99, 10, S.IN_GAME, 0),
            ((30.0, 0.0), (30.0, 0.0), far, 0, 100, 10, S.OUT_OF_TIME, 0),
            ((30.0, 0.0), (30.0, 0.0), far, 0, 0, 999, S.IN_GAME, 0),
            ((30.0, 0.0), (30.0, 0.0), far, 0, 0, 1000, S.OUT_OF_TIME, 0),
            # A goal wins over the ball being out of the area and over a near goalie.
            ((52.0, 0.0), (53.0, 0.0), near_goalie, 0, 100, 10, S.GOAL, 0),
            # The referee judges only kickable distance: a goalie beyond it has to catch
            # (`rules.goalie_catches`, the env's) to end the trial.
            ((50.0, 0.0), (50.0, 0.0), catching_goalie, 0, 0, 10, S.IN_GAME, 0),
        ]
        old, new, pos, take, untouched, cycle, want_status, want_take = (
            np.asarray(c) for c in zip(*cases, strict=True)
        )

        def referee(old, new, pos, take, untouched, cycle):
            return rules.referee(old, new, pos, take, untouched, cycle, 100, 1000)

        status, take_time, new_untouched = self.variant(jax.vmap(referee))(
            old.astype(np.float32),
            new.astype(np.float32),
            pos.astype(np.float32),
            take.astype(np.int32),
            untouched.astype(np.int32),
            cycle.astype(np.int32),
        )
        np.testing.assert_array_equal(np.asarray(status), want_status)
        np.testing.assert_array_equal(np.asarray(take_time), want_take)
        # Untouched counts cycles with no one within kickable distance of the ball.
        nobody_near = np.all(
            np.linalg.norm(pos - new[:, None], axis=-1) > task.KICKABLE_AREA, axis=1
        )
        np.testing.assert_array_equal(
            np.asarray(new_untouched), np.where(nobody_near, untouched + 1, 0)
        )


def test_initial_positions_follow_hfo():
    keys = jax.random.split(jax.random.key(3), 512)
    ball, pos = jax.jit(jax.vmap(rules.initial_positions))(keys)
    chex.assert_trees_all_close((ball[7], pos[7]), rules.initial_positions(keys[7]))
    ball, pos = np.asarray(ball), np.asarray(pos)
    assert ball.shape == (512, 2) and pos.shape == (512, 4, 2)
    assert (ball[:, 0] >= 0).all() and (ball[:, 0] <= 0.2 * LINE).all()
    assert (np.abs(ball[:, 1]) <= 0.8 * task.PITCH_HALF_WIDTH).all()
    np.testing.assert_allclose(pos[:, 2], np.tile([LINE, 0.0], (512, 1)))  # goalie on the line
    defender = pos[:, 3]
    assert (defender[:, 0] >= 0.8 * LINE).all() and (defender[:, 0] <= LINE).all()
    assert (np.abs(defender[:, 1]) <= 0.4 * task.PITCH_WIDTH).all()
    attackers = pos[:, :2]
    assert (attackers[..., 0] >= -0.1).all() and (attackers[..., 0] <= LINE).all()
    assert (np.abs(attackers[..., 1]) <= 0.4 * task.PITCH_WIDTH).all()
    # The two attackers start apart (offsets drawn without replacement), spread over the field.
    assert (np.linalg.norm(attackers[:, 0] - attackers[:, 1], axis=-1) > 1.0).mean() > 0.95
    assert np.ptp(ball[:, 0]) > 0.15 * LINE and np.ptp(defender[:, 1]) > 40


# --- Terminal statuses through env.step, from constructed states ----------------------------


def _scenarios(sim):
    """(name, state, action, params, status, terminated, truncated, cycles)."""
    far = [list(p) for p in sim.FAR_POSITIONS]

    def with_player(i, xy):
        pos = [list(p) for p in far]
        pos[i] = list(xy)
        return pos

    a2d = sim.style_params("agent2d")
    go = A.GO_TO_GOAL  # one cycle, and the agent stays far from the ball
    noop = A.NOOP
    s = sim.make_state
    return [
        ("goal", s((52.0, 0.0), (1.5, 0.0)), go, a2d, S.GOAL, True, False, 1),
        ("goal near top post", s((52.0, 6.8), (1.5, 0.0)), go, a2d, S.GOAL, True, False, 1),
        ("goal near low post", s((52.0, -6.8), (1.5, 0.0)), go, a2d, S.GOAL, True, False, 1),
        # Out the cycle after the ball leaves (HFORef judges where it was last cycle).
        ("past top post", s((52.0, 7.3), (1.5, 0.0)), noop, a2d, S.OUT_OF_BOUNDS, True, False, 2),
        ("past low post", s((52.0, -7.3), (1.5, 0.0)), noop, a2d, S.OUT_OF_BOUNDS, True, False, 2),
        (
            "over the goal line",
            s((52.0, 20.0), (1.5, 0.0)),
            noop,
            a2d,
            S.OUT_OF_BOUNDS,
            True,
            False,
            2,
        ),
        ("over halfway", s((0.5, 0.0), (-1.5, 0.0)), noop, a2d, S.OUT_OF_BOUNDS, True, False, 2),
        (
            "over +y touchline",
            s((30.0, 33.5), (0.0, 1.5)),
            noop,
            a2d,
            S.OUT_OF_BOUNDS,
            True,
            False,
            2,
        ),
        (
            "over -y touchline",
            s((30.0, -33.5), (0.0, -1.5)),
            noop,
            a2d,
            S.OUT_OF_BOUNDS,
            True,
            False,
            2,
        ),
        # The defender stands on the ball (arrived: it does not move), holding it for 2 cycles.
        (
            "defender holds 2 cycles",
            s((30.0, 0.0), pos=with_player(sim.DEFENDER, (30.0, 0.3))),
            noop,
            a2d,
            S.CAPTURED_BY_DEFENSE,
            True,
            False,
            2,
        ),
        (
            "goalie catches",
            s((49.0, 0.0), pos=with_player(sim.GOALIE, (49.0, 0.3))),
            noop,
            a2d,
            S.CAPTURED_BY_DEFENSE,
            True,
            False,
            1,
        ),
        (
            "untouched 100 cycles",
            s((30.0, 0.0), untouched=100),
            go,
            a2d,
            S.OUT_OF_TIME,
            True,
            False,
            1,
        ),
        (
            "untouched, params.max_untouched=3",
            s((30.0, 0.0)),
            noop,
            a2d.replace(max_untouched=3),
            S.OUT_OF_TIME,
            True,
            False,
            4,
        ),
        (
            "frames limit",
            s((30.0, 0.0), cycle=999),
            go,
            a2d,
            S.OUT_OF_TIME,
            False,
            True,
            1,
        ),
        (
            "frames limit, params.max_cycles=12",
            s((30.0, 0.0), cycle=10),
            noop,
            a2d.replace(max_cycles=12),
            S.OUT_OF_TIME,
            False,
            True,
            2,
        ),
        ("in game, NOOP", s((30.0, 0.0)), noop, a2d, S.IN_GAME, False, False, 4),
        ("in game, move", s((30.0, 0.0)), go, a2d, S.IN_GAME, False, False, 1),
    ]


@pytest.fixture(scope="module")
def scenario_results(sim):
    scenarios = _scenarios(sim)
    names, states, actions, params, *_ = zip(*scenarios, strict=True)
    return scenarios, sim.run_step(list(states), list(actions), list(params))


def test_each_terminal_status_from_constructed_states(scenario_results):
    scenarios, (obs, state, reward, terminated, truncated, info) = scenario_results
    seen = set()
    for i, (name, _, _, _, status, term, trunc, cycles) in enumerate(scenarios):
        got = (int(info["status"][i]), bool(terminated[i]), bool(truncated[i]))
        assert got == (status, term, trunc), name
        assert int(info["cycles"][i]) == cycles, name
        want_reward = {S.GOAL: 1000.0, S.IN_GAME: -1.0}.get(status, -1000.0)
        assert reward[i] == want_reward, name
        seen.add(status)
    assert set(task.TERMINAL_STATUSES) <= seen


def test_terminal_steps_reset_and_keep_the_final_observation(scenario_results, sim):
    scenarios, (obs, state, _, terminated, truncated, info) = scenario_results
    done = terminated | truncated
    assert done.sum() >= 10 and (~done).sum() >= 2
    # Auto-reset: a fresh trial, whose observation is the one returned.
    assert (state.cycle[done] == 0).all() and (state.steps[done] == 0).all()
    assert (state.untouched[done] == 0).all() and (state.take_time[done] == 0).all()
    assert (state.ball_vel[done] == 0).all() and (state.vel[done] == 0).all()
    assert (state.ball_pos[done, 0] <= 0.2 * LINE).all()
    fresh_obs = np.asarray(
        sim.observe_batch()(sim._pad(jax.tree.map(jnp.asarray, state), len(obs)))[0]
    )
    np.testing.assert_allclose(obs, fresh_obs[: len(obs)], atol=1e-6)
    # The final observation is the terminal world's, not the fresh one's.
    final = info["final_observation"]
    np.testing.assert_array_equal(final, np.asarray(task.select_features(info["hfo_features"])))
    ball_x = task.FEATURE_INDEX["ball_x"]
    goal_rows = [i for i, s in enumerate(scenarios) if s[4] == S.GOAL]
    final_ball_x = task.unnormalize(
        final[goal_rows, task.SELECTED_FEATURES.index(ball_x)], *task.X_RANGE
    )
    assert (np.asarray(final_ball_x) > LINE).all()
    # In game, nothing resets: the final observation is the observation.
    np.testing.assert_array_equal(final[~done], obs[~done])
    assert (state.cycle[~done] > 10).all() and (state.steps[~done] == 4).all()


def test_final_observation_equals_the_pre_reset_observation(sim):
    """The same cycle with a looser limit does not end the trial: its observation is exactly
    the final observation of the trial that did end."""
    a2d = sim.style_params("agent2d")
    untouched = sim.make_state((30.0, 0.0), untouched=100)
    frames = sim.make_state((30.0, 0.0), cycle=999)
    states = [untouched, untouched, frames, frames]
    params = [a2d, a2d.replace(max_untouched=1000), a2d, a2d.replace(max_cycles=5000)]
    key = jax.random.key(11)
    keys = jnp.stack([key] * 4)
    obs, _, _, terminated, truncated, info = sim.run_step(states, [A.GO_TO_GOAL] * 4, params, keys)
    np.testing.assert_array_equal(terminated | truncated, [True, False, True, False])
    np.testing.assert_array_equal(info["final_observation"][0], obs[1])
    np.testing.assert_array_equal(info["final_observation"][2], obs[3])
    assert not np.allclose(obs[0], obs[1]) and not np.allclose(obs[2], obs[3])


def test_scripted_policies_reach_every_terminal_status(sim):
    seen = {}
    for seed, policy, *steps in ((0, "scripted"), (2, "uniform", 150)):
        status = sim.rollout(seed, policy, *steps)["status"]
        for s in task.TERMINAL_STATUSES:
            seen[s] = seen.get(s, 0) + int((status == s).sum())
    assert all(seen[s] > 0 for s in task.TERMINAL_STATUSES), seen
    assert env_module.MAX_UNTOUCHED == 100 and env_module.MAX_CYCLES == 1000
