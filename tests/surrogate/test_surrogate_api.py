"""The gymnax-style API: jit and vmap everywhere, determinism, actions, bad input."""

import dataclasses

import chex
import jax
import jax.extend
import jax.numpy as jnp
import numpy as np
import pytest

import surrogate
from otlpp_jax import task
from surrogate import calibration, styles
from surrogate import env as env_module

A = task.Action


class PublicFunctionsTest(chex.TestCase):
    """Style sampling and the task's helpers jit and vmap; the batch equals one call per element.

    (The other public functions are checked where they are used: the rules in
    test_surrogate_rules, the features in test_surrogate_features, reset, step, observe and
    the calibration policies below, through the shared compiled functions.)"""

    def _check(self, fn, *batched_args):
        out = self.variant(jax.vmap(fn))(*batched_args)
        n = jax.tree.leaves(batched_args)[0].shape[0]
        for i in (0, n - 1):
            one = fn(*jax.tree.map(lambda x, i=i: x[i], batched_args))
            chex.assert_trees_all_close(jax.tree.map(lambda x, i=i: x[i], out), one, atol=1e-5)
        return out

    @chex.variants(with_jit=True, without_jit=True)
    def test_styles_and_task_helpers(self):
        keys = jax.random.split(jax.random.key(2), 4)
        sampled = self._check(styles.random_style, keys)
        styles.validate(sampled)
        actions = jnp.arange(task.NUM_ACTIONS, dtype=jnp.int32)
        resolved = self._check(task.resolve_action, actions, actions % 2 == 0)
        self._check(task.reward, jnp.arange(6, dtype=jnp.int32))
        np.testing.assert_array_equal(
            task.reward(jnp.arange(6)), [-1, 1000, -1000, -1000, -1000, -1000]
        )
        chex.assert_shape(resolved, (task.NUM_ACTIONS,))


def test_observe_and_policies_batched_equal_eager(sim):
    """The shared jitted, vmapped observe and calibration policies equal eager calls."""
    _, states = sim.reset_batch()(
        jax.random.split(jax.random.key(3), sim.BATCH), sim.mixed_params()
    )
    obs, hfo = sim.observe_batch()(states)
    chex.assert_shape(hfo, (sim.BATCH, task.NUM_HFO_FEATURES))
    np.testing.assert_array_equal(obs, task.select_features(hfo))
    keys = jax.random.split(jax.random.key(4), sim.BATCH)
    i = sim.BATCH - 1
    eager_obs, eager_hfo = env_module.observe(jax.tree.map(lambda x: x[i], states))
    np.testing.assert_allclose(obs[i], eager_obs, atol=1e-5)
    np.testing.assert_allclose(hfo[i], eager_hfo, atol=1e-5)
    for index, name in enumerate(sim.POLICY_NAMES):
        actions = np.asarray(sim.policy_batch()(jnp.int32(index), keys, states))
        assert ((actions >= 0) & (actions < task.NUM_ACTIONS)).all(), name
        if name in calibration.POLICIES:
            assert actions[i] == int(calibration.POLICIES[name](keys[i], hfo[i])), name
        else:
            assert len(np.unique(actions)) == task.NUM_ACTIONS
    assert (np.asarray(sim.policy_batch()(jnp.int32(1), keys, states)) == task.Action.NOOP).all()


def test_policy_by_index_is_each_named_policy(sim):
    """`calibration.policy_by_index` (one program for every fixed policy) acts as each policy
    of `calibration.POLICIES` called by name, on the same keys and states."""
    _, states = sim.reset_batch()(
        jax.random.split(jax.random.key(5), sim.BATCH), sim.mixed_params()
    )
    _, hfo = sim.observe_batch()(states)
    keys = jax.random.split(jax.random.key(6), sim.BATCH)
    by_index = jax.jit(jax.vmap(calibration.policy_by_index, in_axes=(None, 0, 0)))
    for index, (name, policy) in enumerate(calibration.POLICIES.items()):
        np.testing.assert_array_equal(
            by_index(jnp.int32(index), keys, hfo), jax.vmap(policy)(keys, hfo), err_msg=name
        )


def test_step_vmaps_over_keys_states_actions_and_mixed_params(sim):
    """One batch mixing the five styles: each env equals an eager, unbatched step."""
    n = sim.BATCH
    _, states = sim.reset_batch()(jax.random.split(jax.random.key(5), n), sim.mixed_params())
    actions = jnp.arange(n, dtype=jnp.int32) % task.NUM_ACTIONS
    keys = jax.random.split(jax.random.key(6), n)
    out = sim.step_batch()(keys, states, actions, sim.mixed_params())
    obs, next_states, reward, terminated, truncated, info = out
    chex.assert_shape(obs, (n, task.NUM_FEATURES))
    chex.assert_shape([reward, terminated, truncated, info["status"], info["cycles"]], (n,))
    chex.assert_shape([info["hfo_features"]], (n, task.NUM_HFO_FEATURES))
    chex.assert_shape(info["final_observation"], (n, task.NUM_FEATURES))
    chex.assert_trees_all_equal_shapes_and_dtypes(next_states, states)
    per_env = sim.stack_params([sim.style_params(sim.STYLE_NAMES[i]) for i in sim.style_of_env()])
    chex.assert_trees_all_equal(per_env, sim.mixed_params())  # styles.stack mixes all five
    assert next_states.pos.dtype == jnp.float32 and next_states.cycle.dtype == jnp.int32

    # Without jit, without vmap: the last env (receptivity, a kick action).
    i = n - 1
    env, params = surrogate.make(sim.STYLE_NAMES[sim.style_of_env()[i]])
    one = env.step(keys[i], jax.tree.map(lambda x: x[i], states), int(actions[i]), params)
    chex.assert_trees_all_close(jax.tree.map(lambda x: x[i], out), one, atol=1e-4)


def test_same_key_same_trajectory_different_keys_differ(sim):
    first = sim.rollout.__wrapped__(7, "random", 25)
    again = sim.rollout.__wrapped__(7, "random", 25)
    other = sim.rollout.__wrapped__(8, "random", 25)
    chex.assert_trees_all_equal(first, again)
    assert not np.allclose(first["state"].pos, other["state"].pos)
    assert not np.array_equal(first["action"], other["action"])
    # Within one batch the envs differ too (each has its own key).
    assert np.unique(first["initial"]["ball_pos"], axis=0).shape[0] == sim.BATCH


def test_auto_reset_during_play(sim):
    run = sim.rollout(0, "scripted")
    done = run["terminated"] | run["truncated"]
    assert done.sum() > 50
    state = run["state"]
    assert (state.cycle[done] == 0).all() and (state.steps[done] == 0).all()
    assert (state.untouched[done] == 0).all() and (state.ball_vel[done] == 0).all()
    # Every episode counts its steps from the reset: steps after a reset start at 1.
    steps_before = np.concatenate([np.zeros((1, sim.BATCH), np.int32), state.steps[:-1]])
    np.testing.assert_array_equal(state.steps[~done], steps_before[~done] + 1)
    np.testing.assert_array_equal(run["final_obs"][~done], run["obs"][~done])
    assert not np.allclose(run["final_obs"][done], run["obs"][done])
    np.testing.assert_array_equal(run["final_obs"], task.select_features(run["hfo"]))
    # rcssserver's trial reset moves the players and keeps their bodies: the agent faces the
    # way the last trial left it, on another spot.
    facing = task.SELECTED_FEATURE_NAMES.index("self_orientation")
    np.testing.assert_array_equal(run["obs"][done][:, facing], run["final_obs"][done][:, facing])
    assert not np.allclose(run["obs"][done][:, :2], run["final_obs"][done][:, :2])


def test_noop_runs_four_cycles_other_actions_one(sim):
    n = sim.BATCH
    _, states = sim.reset_batch()(jax.random.split(jax.random.key(9), n), sim.mixed_params())
    actions = jnp.arange(n, dtype=jnp.int32) % task.NUM_ACTIONS
    out = sim.step_batch()(
        jax.random.split(jax.random.key(10), n), states, actions, sim.mixed_params()
    )
    _, next_states, _, terminated, truncated, info = jax.tree.map(np.asarray, out)
    live = ~(terminated | truncated)
    assert live.mean() > 0.9
    hfo = np.asarray(sim.observe_batch()(states)[1])
    kickable = hfo[:, task.FEATURE_INDEX["able_to_kick"]] > 0
    resolved = np.asarray(task.resolve_action(actions, kickable))
    want = np.where(resolved == A.NOOP, task.NOOP_HOLD_STEPS, 1)
    np.testing.assert_array_equal(info["cycles"][live], want[live])
    np.testing.assert_array_equal(next_states.cycle[live], want[live])
    np.testing.assert_array_equal(next_states.steps[live], 1)
    np.testing.assert_array_equal(info["episode_cycles"][live], want[live])
    assert (want[live] == 4).sum() > 10 and (want[live] == 1).sum() > 100


def test_kick_without_the_ball_goes_to_the_ball(sim):
    """SHOOT, dribbles and PASS without the ball are GO_TO_BALL (task.resolve_action), except
    that HFO's 'last action success possible' feature reports the kick as impossible."""
    assert task.NO_BALL_FALLBACK == A.GO_TO_BALL
    np.testing.assert_array_equal(
        task.resolve_action(jnp.arange(11), False), [5, 5, 5, 5, 4, 5, 6, 7, 8, 9, 10]
    )
    np.testing.assert_array_equal(task.resolve_action(jnp.arange(11), True), np.arange(11))
    ball = (30.0, 5.0)
    pos = ((27.0, 3.0), (10.0, 30.0), (52.5, 0.0), (45.0, -20.0))
    no_ball = sim.make_state(ball, pos=pos, body=(0.3, 0.0, 0.0, 0.0))
    with_ball = sim.make_state(ball, pos=((29.5, 4.8), *pos[1:]))
    kicks = [A.SHOOT, A.SHORT_DRIBBLE, A.LONG_DRIBBLE, A.PASS]
    actions = [A.GO_TO_BALL, *kicks, A.GO_TO_BALL, *kicks]
    states = [no_ball] * 5 + [with_ball] * 5
    keys = jnp.stack([jax.random.key(12)] * 10)
    obs, state, _, _, _, info = sim.run_step(states, actions, keys=keys)
    hfo = info["hfo_features"]
    ok = task.FEATURE_INDEX["last_action_success_possible"]
    others = np.arange(task.NUM_HFO_FEATURES) != ok
    for i in range(1, 5):
        np.testing.assert_array_equal(obs[i], obs[0])
        np.testing.assert_array_equal(hfo[i][others], hfo[0][others])
        np.testing.assert_array_equal(state.pos[i], state.pos[0])
        assert hfo[i][ok] == -1.0 and not state.last_action_ok[i]
    assert hfo[0][ok] == 1.0
    assert state.pos[0, 0, 0] > 27.0  # it moved toward the ball
    # With the ball SHOOT, DRIBBLE and PASS kick it, differently from going to it; so does
    # DRIBBLE_TO (Body_Dribble2008): the ball 0.54 m ahead, a dash would run into it.
    assert (hfo[5:, ok] == 1.0).all()
    speeds = np.linalg.norm(state.ball_vel[5:], axis=-1)
    assert speeds[0] < 1e-6 and (speeds[1:] > 0.3).all()
    assert state.ball_pos[8, 0] > ball[0] and state.pos[8, 0, 0] == pytest.approx(29.5)
    assert np.unique(np.round(state.ball_vel[6:], 4), axis=0).shape[0] == 4


def test_out_of_range_action_is_clamped_under_jit(sim):
    states = [
        sim.make_state((30.0, 0.0), pos=((29.5, 0.2), (10.0, 30.0), (52.5, 0.0), (45.0, -20.0)))
    ]
    keys = jnp.stack([jax.random.key(13)] * 6)
    actions = [99, task.NUM_ACTIONS - 1, 11, -5, 0, -1]
    out = sim.run_step(states * 6, actions, keys=keys)
    for clamped, valid in ((0, 1), (2, 1), (3, 4), (5, 4)):
        chex.assert_trees_all_equal(
            jax.tree.map(lambda x, c=clamped: x[c], out), jax.tree.map(lambda x, v=valid: x[v], out)
        )
    # ...and the clamp really picked the end of the range: SHOOT (0) differs from GO_AWAY (10).
    assert not np.array_equal(out[1].ball_vel[0], out[1].ball_vel[4])


# --- Bad input: clear errors, eagerly, naming the value ----------------------------------


def test_unknown_style_name():
    with pytest.raises(ValueError, match=r"'nope'.*agent2d"):
        surrogate.make("nope")
    with pytest.raises(TypeError, match="TeammateStyle"):
        surrogate.make(3)


@pytest.mark.parametrize(
    ("field", "value"), [("shoot_range", 100.0), ("pass_tendency", -0.1), ("run_power", np.nan)]
)
def test_out_of_range_style_value(field, value):
    style = dataclasses.replace(surrogate.STYLES["agent2d"], **{field: value})
    low, high = surrogate.STYLE_BOUNDS[field]
    with pytest.raises(ValueError, match=rf"{field}=.*{value}.*\[{low}, {high}\]"):
        surrogate.make(style)


def test_named_styles_are_valid():
    assert set(surrogate.STYLES) == {"agent2d", "aut", "gliders", "helios", "receptivity"}
    for name, style in surrogate.STYLES.items():
        env, params = surrogate.make(name)
        assert params.style is style
        assert surrogate.make(style)[1].style is style
    stacked = styles.stack(list(surrogate.STYLES.values()))
    for field in styles.FIELDS:
        chex.assert_shape(getattr(stacked, field), (5,))
    styles.validate(stacked)


@pytest.mark.parametrize(
    "bad_key",
    [
        jax.random.split(jax.random.key(0), 3),  # a batch of typed keys
        jnp.zeros((3,), jnp.uint32),  # raw key of the wrong length
        jnp.zeros((4, 2), jnp.uint32),  # a batch of raw keys
        jnp.zeros((2,), jnp.int32),  # right shape, wrong dtype
    ],
    ids=["typed-batch", "raw-3", "raw-batch", "raw-int32"],
)
def test_key_of_the_wrong_shape(bad_key):
    env, params = surrogate.make("agent2d")
    _, state = env.reset(jax.random.key(0), params)
    shape = re_shape(bad_key)
    with pytest.raises(ValueError, match=rf"got shape {shape}"):
        env.reset(bad_key, params)
    with pytest.raises(ValueError, match=rf"got shape {shape}"):
        env.step(bad_key, state, 0, params)


def re_shape(key):
    return str(tuple(key.shape)).replace("(", r"\(").replace(")", r"\)")


def test_raw_uint32_keys_are_accepted():
    env, params = surrogate.make("agent2d")
    obs, _ = env.reset(jax.random.PRNGKey(0), params)
    chex.assert_shape(obs, (task.NUM_FEATURES,))


@pytest.mark.parametrize(
    "action", [11, -1, 3.5, np.int64(20), np.array([0, 12]), jnp.array(-3)], ids=str
)
def test_action_outside_range_eagerly(action):
    env, params = surrogate.make("agent2d")
    _, state = env.reset(jax.random.key(0), params)
    with pytest.raises(
        ValueError, match=r"action .* is not a valid action: expected an integer in 0\.\.10"
    ):
        env.step(jax.random.key(1), state, action, params)
    with pytest.raises(ValueError) as error:
        env.step(jax.random.key(1), state, action, params)
    assert repr(action) in str(error.value)


def _equations(jaxpr):
    """Every equation of `jaxpr`, those of its sub-programs (loops, conds, jits) included."""
    return sum(
        1 + sum(_equations(sub) for sub in jax.extend.core.jaxprs_in_params(eqn.params))
        for eqn in jaxpr.eqns
    )


def test_the_step_holds_one_copy_of_the_cycle():
    """A step is its decision's cycle and NOOP's held cycles in one loop body, so XLA compiles
    the cycle once (a second copy made every program that plays the surrogate compile 1.45x
    longer): the step's program is one cycle and a little bookkeeping."""
    env, params = surrogate.make("agent2d")
    key = jax.random.key(0)
    _, state = env.reset(key, params)
    action = jnp.int32(A.NOOP)
    step = _equations(jax.make_jaxpr(env._step)(key, state, action, params).jaxpr)
    cycle = _equations(jax.make_jaxpr(env_module._simulate_cycle)(key, state, action, params).jaxpr)
    assert cycle < step < 1.25 * cycle, (step, cycle)
