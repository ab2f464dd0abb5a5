"""The bridge's feature and action mapping against a trace recorded from real HFO."""

import jax
import jax.numpy as jnp
import numpy as np

from hfo_bridge import env as bridge
from otlpp_jax import task
from surrogate import features as surrogate_features

F = task.FEATURE_INDEX


def _xy(features, index):
    return np.stack(
        [
            np.asarray(task.unnormalize(features[:, index], *task.X_RANGE)),
            np.asarray(task.unnormalize(features[:, index + 1], *task.Y_RANGE)),
        ],
        axis=-1,
    )


def test_task_features_reproduce_real_hfo(trace):
    """The task's 24 features computed from positions equal what real HFO sent (fullstate)."""
    feats = trace["features"]
    feats = feats[(feats != task.FEAT_INVALID).all(axis=1)]
    assert len(feats) > 1000
    me, ball, mate = _xy(feats, F["self_x"]), _xy(feats, F["ball_x"]), _xy(feats, F["teammate_x"])
    first, second = _xy(feats, F["opponent1_x"]), _xy(feats, F["opponent2_x"])
    first_is_goalie = (feats[:, F["opponent1_uniform_number"]] == 1)[:, None]
    goalie = np.where(first_is_goalie, first, second)
    defender = np.where(first_is_goalie, second, first)
    pos = np.stack([me, mate, goalie, defender], axis=1)
    body = np.asarray(task.unnormalize(feats[:, F["self_orientation"]], -np.pi, np.pi))
    stamina = np.asarray(task.unnormalize(feats[:, F["stamina"]], 0.0, task.OBSERVED_STAMINA_MAX))
    last_ok = feats[:, F["last_action_success_possible"]] > 0

    def one(p, b, bl, s, ok):
        zeros = jnp.zeros(3)
        return surrogate_features.hfo_features(
            p, jnp.concatenate([b[None], zeros]), bl, jnp.concatenate([s[None], zeros]), ok
        )

    computed = np.asarray(jax.vmap(one)(pos, body, ball, stamina, last_ok))
    kick = F["able_to_kick"]
    others = [i for i in range(task.NUM_HFO_FEATURES) if i != kick]
    np.testing.assert_allclose(computed[:, others], feats[:, others], atol=1e-4)
    # HFO's able_to_kick is librcsc's isKickable: within the kickable area less a buffer
    # (0.055 m when the ball is seen this cycle, more when older); outside that band they agree.
    distance = np.linalg.norm(ball - me, axis=1)
    band = (distance > task.KICKABLE_AREA - 0.255) & (distance <= task.KICKABLE_AREA)
    np.testing.assert_array_equal(computed[~band, kick], feats[~band, kick])
    assert (feats[distance > task.KICKABLE_AREA - 0.055, kick] == task.FEAT_MIN).all()
    assert set(np.unique(feats[:, F["teammate_uniform_number"]])) == {7.0}
    assert set(np.unique(feats[:, F["opponent1_uniform_number"]])) == {1.0, 2.0}


def test_recorded_actions_map_as_the_bridge_maps(trace):
    """Fallback and HFO command of every recorded step, as the bridge computes them now."""
    for features, action, resolved, command, params in zip(
        trace["features"],
        trace["action"],
        trace["resolved"],
        trace["command"],
        trace["params"],
        strict=True,
    ):
        kickable = bool(features[F["able_to_kick"]] > 0)
        assert bridge.resolve(int(action), kickable) == resolved
        assert int(task.resolve_action(int(action), kickable)) == resolved
        got_command, got_params = bridge.hfo_command(int(resolved), features)
        assert got_command == command
        np.testing.assert_allclose(got_params, params[~np.isnan(params)], atol=1e-6)
    # Every action was tried; kick actions were resolved with and without the ball.
    assert set(np.unique(trace["action"])) == set(range(task.NUM_ACTIONS))
    kicks = np.isin(trace["action"], task.KICK_ACTIONS)
    assert (kicks & (trace["resolved"] == task.NO_BALL_FALLBACK)).any()
    assert (kicks & (trace["resolved"] == trace["action"])).any()


def test_noop_is_held_four_cycles_and_other_actions_one(trace):
    in_game = trace["status"] == task.Status.IN_GAME
    noop = trace["resolved"] == task.Action.NOOP
    assert (trace["cycles"][in_game & noop] == task.NOOP_HOLD_STEPS).all()
    assert (trace["cycles"][in_game & ~noop] == 1).all()
    assert (trace["cycles"][~in_game] <= task.NOOP_HOLD_STEPS).all()


def test_every_recorded_episode_ends_with_one_terminal_status(trace):
    keys = list(zip(trace["teammate"], trace["episode"], strict=True))
    for key in dict.fromkeys(keys):
        rows = [i for i, k in enumerate(keys) if k == key]
        statuses = trace["status"][rows]
        assert (statuses[:-1] == task.Status.IN_GAME).all()
        assert statuses[-1] in [int(s) for s in task.TERMINAL_STATUSES]
    assert {"base", "helios"} <= set(trace["teammate"])


def test_move_targets_use_hfo_coordinates():
    """MOVE_TO/DRIBBLE_TO take HFO's offense frame: x_m = 26.25 + 31.5 x, y_m = 37.4 y."""
    for x in np.linspace(-1, 1, 5):
        for y in np.linspace(-1, 1, 5):
            np.testing.assert_allclose(
                bridge.normalize_xy(26.25 + 31.5 * x, 37.4 * y), (x, y), atol=1e-9
            )
    goal = bridge.normalize_xy(*task.GOAL_CENTRE)
    np.testing.assert_allclose(goal, (5 / 6, 0.0), atol=1e-9)


def test_moves_away_stay_on_the_half_field():
    me, other = np.array([2.0, 30.0]), np.array([10.0, 25.0])
    x, y = bridge.away_from(me, other)
    assert x == bridge.FIELD_MARGIN
    assert y == task.PITCH_HALF_WIDTH - bridge.FIELD_MARGIN
    x, y = bridge.away_from(np.array([30.0, 0.0]), np.array([30.0, 0.0]))
    assert (x, y) == (20.0, 0.0)  # on top of the other player: straight back


def test_rewards_are_the_tasks():
    for status in task.Status:
        assert bridge.REWARDS[int(status)] == float(task.reward(status))
