"""HFOEnv and the validation loop against a fake HFOEnvironment: the faults CI cannot stage
with a real server (it dies mid-episode), plus results-file and statistics handling."""

import json

import jax
import jax.numpy as jnp
import numpy as np
import pytest
import scipy.stats
from hfo_fakes import FakeHFO, FakeServer

from hfo_bridge import agents, validate
from hfo_bridge.env import HFO_ACTIONS, HFOEnv, ServerDown, check_action
from hfo_bridge.link import LocalLink, ProcessLink
from otlpp_jax import task

A = task.Action


def _base_rows(trace):
    rows = trace["teammate"] == "base"
    return trace["next_features"][rows], trace["status"][rows]


def _env(trace, down_at=None):
    features, statuses = _base_rows(trace)
    fake = FakeHFO(features, statuses, down_at)
    return HFOEnv(LocalLink(fake)), fake


def test_step_follows_the_task_contract(trace):
    env, fake = _env(trace)
    first = env.features.copy()
    obs, reward, terminated, truncated, info = env.step(A.SHOOT)
    assert obs.shape == (task.NUM_FEATURES,)
    np.testing.assert_array_equal(obs, env.features[list(task.SELECTED_FEATURES)])
    # Without the ball (recorded state) SHOOT falls back to GO_TO_BALL: HFO's INTERCEPT.
    assert first[task.FEATURE_INDEX["able_to_kick"]] < 0
    assert info["action"] == task.NO_BALL_FALLBACK
    assert fake.acts == [(HFO_ACTIONS["INTERCEPT"], ())]
    assert reward == task.IN_GAME_REWARD and not terminated and not truncated
    fake.acts.clear()
    env.step(A.NOOP)
    assert fake.acts == [(HFO_ACTIONS["NOOP"], ())] * task.NOOP_HOLD_STEPS


def test_episode_end_reports_status_and_resets_counters(trace):
    env, _ = _env(trace)
    _, statuses = _base_rows(trace)
    end = int(np.argmax(statuses != task.Status.IN_GAME))
    for _ in range(end):
        env.step(A.GO_TO_GOAL)
    _, reward, terminated, truncated, info = env.step(A.GO_TO_GOAL)
    assert info["status"] == statuses[end] and terminated and not truncated
    assert reward == float(task.reward(statuses[end]))
    assert info["episode_steps"] == end + 1 and not info["final_observation_valid"]
    assert env.episode_steps == 0


@pytest.mark.parametrize("bad", [11, -1, 2.0, True, "SHOOT", [1, 2]])
def test_bad_action_names_the_valid_ones(bad):
    with pytest.raises(ValueError, match="0..10 \\(SHOOT, SHORT_DRIBBLE"):
        check_action(bad)


def test_wrong_feature_count_is_refused():
    with pytest.raises(ValueError, match="needs 24"):
        HFOEnv(LocalLink(FakeHFO(np.zeros((1, 30), np.float32), [0])))


def test_server_down_mid_episode_raises(trace):
    env, _ = _env(trace, down_at=5)
    with pytest.raises(ServerDown):
        for _ in range(10):
            env.step(A.GO_TO_BALL)


def test_agent_process_death_is_server_down(tmp_path):
    """The child holding HFO's client dies (here: its libhfo_c.so cannot load)."""
    root = tmp_path / "hfo"
    (root / "hfo").mkdir(parents=True)
    (root / "hfo" / "__init__.py").write_text("")
    (root / "hfo" / "libhfo_c.so").write_text("not a library")

    class Server:
        config_dir, port, team_name, log_dir = str(root), 6000, "base_left", tmp_path
        game_log_dir = None

    Server.root = root
    with pytest.raises(ServerDown, match="died"):
        ProcessLink(Server(), timeout=60)


class CountingAgent(agents.FunctionAgent):
    """A fixed policy (GO_TO_GOAL) that counts the steps it saw."""

    def __init__(self):
        self.steps = 0

    def act(self, obs, features):
        self.steps += 1
        return int(A.GO_TO_GOAL)

    def warmup(self):
        pass


def test_server_death_mid_run_counts_every_episode_once(trace, tmp_path):
    features, statuses = _base_rows(trace)
    servers = []

    seeds = []

    def connect(spec, port, seed, in_process):
        # The first server dies 30 cycles into the run (mid-episode); later ones live.
        server = FakeServer(9000 + len(servers))
        down_at = 30 if not servers else None
        servers.append(server)
        seeds.append(seed)
        return server, HFOEnv(LocalLink(FakeHFO(features, statuses, down_at)))

    spec = {"out": str(tmp_path), "seed": 0}
    records = []
    restarts = validate.run_episodes(
        spec, range(6), agent=CountingAgent(), on_record=records.append, connect=connect
    )
    assert restarts == 1 and len(servers) == 2 and all(s.stopped for s in servers)
    assert [r["episode"] for r in records] == list(range(6))
    assert {r["port"] for r in records} <= {9000, 9001}
    assert all(r["status"] in validate.OUTCOMES for r in records)
    # Each server is seeded from the episode it starts at (`validate.server_seed`).
    resumed_at = min(r["episode"] for r in records if r["port"] == 9001)
    assert seeds == [validate.server_seed(spec, 0), validate.server_seed(spec, resumed_at)]


def test_servers_of_a_run_and_of_other_runs_get_distinct_seeds():
    """Each worker's server (its share starts at another episode) and each run seed gets its
    own bin/HFO --seed, so no two servers replay the same trial starts."""
    seeds = {
        validate.server_seed({"seed": seed}, first) for seed in range(10) for first in range(1000)
    }
    assert len(seeds) == 10 * 1000
    assert all(0 <= seed < 2**31 for seed in seeds)


def test_results_file_survives_torn_lines_and_resumes(tmp_path):
    for i in (0, 1, 1, 3):
        validate.append_result(tmp_path, {"episode": i, "status": "GOAL", "try": i})
    with open(tmp_path / validate.RESULTS, "a") as f:
        f.write('{"episode": 4, "sta')  # the process died while writing
    done = validate.read_results(tmp_path)
    assert sorted(done) == [0, 1, 3]
    lines = (tmp_path / validate.RESULTS).read_text().splitlines()
    assert json.loads(lines[0])["episode"] == 0


@pytest.mark.parametrize("goals,n", [(0, 10), (3, 10), (250, 500), (10, 10)])
def test_wilson_interval_matches_scipy(goals, n):
    ci = scipy.stats.binomtest(goals, n).proportion_ci(method="wilson")
    np.testing.assert_allclose(validate.wilson_interval(goals, n), (ci.low, ci.high), atol=1e-9)


def test_summary_counts_outcomes_and_speed():
    records = [
        {"status": "GOAL", "steps": 10, "cycles": 12, "seconds": 0.5, "port": 1},
        {"status": "GOAL", "steps": 20, "cycles": 25, "seconds": 0.5, "port": 1},
        {"status": "OUT_OF_BOUNDS", "steps": 30, "cycles": 30, "seconds": 1.0, "port": 2},
        {"status": "CAPTURED_BY_DEFENSE", "steps": 40, "cycles": 41, "seconds": 2.0, "port": 2},
    ]
    summary = validate.summarize(records)
    assert summary["goal_fraction"] == 0.5 and summary["servers"] == 2
    assert summary["outcomes"]["OUT_OF_TIME"] == 0.0
    assert summary["steps_per_second"] == 100 / 4.0
    assert "0.500" in validate.report(
        {"method": "policy", "teammate": "base", "library": "x", "episodes": 4}, summary
    )


def test_gym_env_over_the_bridge(trace):
    gymnasium = pytest.importorskip("gymnasium")
    from hfo_bridge.env import make_gym_env

    env, _ = _env(trace)
    gym_env = make_gym_env(env)
    assert isinstance(gym_env, gymnasium.Env)
    gym_env.step(A.GO_TO_BALL)  # mid-episode: reset plays NOOP to the trial's end
    obs, info = gym_env.reset()
    assert gym_env.observation_space.contains(obs) and env.episode_steps == 0
    assert info["hfo_features"].shape == (task.NUM_HFO_FEATURES,)
    obs, reward, terminated, truncated, _ = gym_env.step(A.GO_TO_GOAL)
    assert gym_env.action_space.n == task.NUM_ACTIONS and reward == task.IN_GAME_REWARD


def test_numpy_greedy_is_dqn_greedy(trace):
    from otlpp_jax import dqn

    params = dqn.init_params(jax.random.key(3), dqn.DQNConfig())
    greedy = agents.numpy_greedy(params)
    observations = trace["features"][:, list(task.SELECTED_FEATURES)][::10]
    expected = np.asarray(dqn.greedy(params, observations))
    assert [greedy(obs) for obs in observations] == expected.tolist()
    assert len(set(expected.tolist())) > 1  # the check can tell actions apart


class _CallLog:
    """An agent that logs the loop's calls and checks that each observe gets the state and
    action of the act at the same place in the sequence."""

    def __init__(self):
        self.calls, self.acted, self.observed = [], [], 0

    def act(self, obs, features):
        action = [A.GO_TO_GOAL, A.GO_TO_BALL][len(self.acted) % 2]
        self.acted.append((obs.copy(), action))
        self.calls.append("act")
        return action

    def observe(self, obs, action, reward, next_obs, terminated, truncated, done, key):
        acted_obs, acted_action = self.acted[self.observed]
        np.testing.assert_array_equal(obs, acted_obs)
        assert action == acted_action
        self.observed += 1
        self.calls.append("observe")

    def warmup(self):
        """Nothing to compile."""

    def summary(self):
        return {}


def test_next_action_is_chosen_before_the_step_is_observed(trace):
    """play_episode acts in the next state before observing the step into it (so learning
    overlaps the server's next step); every step is observed once, with its own action."""
    env, _ = _env(trace)
    agent = _CallLog()
    record, _ = validate.play_episode(env, agent, jax.random.key(0))
    steps = record["steps"]
    assert steps > 2
    assert agent.calls == ["act"] + ["act", "observe"] * (steps - 1) + ["observe"]


@pytest.mark.parametrize("block", [1, 4])
def test_learner_agent_is_the_cores_replay_and_update_step_by_step(trace, block):
    """LearnerAgent's jitted step (NumPy transitions in) against a plain loop over the core's
    replay buffer and `dqn.update` (jnp transitions in), from the same keys: one update a
    step (the paper's), and 4 updates every 4 steps (one call a block), restored from its
    `state()` in the middle of a block."""
    from otlpp_jax import dqn, loop, replay

    config = dqn.DQNConfig(
        hidden_sizes=(8,),
        batch_size=4,
        buffer_size=32,
        learning_starts=6,
        exploration_steps=20,
        train_frequency=block,
        gradient_steps=block,
    )
    observations = trace["features"][:, list(task.SELECTED_FEATURES)][:22].astype(np.float32)
    agent = agents.LearnerAgent(jax.random.key(5), config)
    init_key, _ = jax.random.split(jax.random.key(5))
    train_state = dqn.init(init_key, config)
    buffer = loop.make_buffer(config)
    buffer_state = buffer.init(replay.example_transition(config.num_features))
    keys = jax.random.split(jax.random.key(6), len(observations) - 1)
    for step, (key, obs, next_obs) in enumerate(
        zip(keys, observations[:-1], observations[1:], strict=True)
    ):
        action, reward, terminated = step % task.NUM_ACTIONS, 0.1 * step, step % 7 == 6
        agent.observe(obs, action, reward, next_obs, terminated, False, terminated, key)
        if step == 9:  # a checkpoint between trials, in the middle of a block of 4
            saved = jax.tree.map(np.asarray, agent.state())
            agent = agents.LearnerAgent(jax.random.key(99), config).restore(saved)
        buffer_state = buffer.add(
            buffer_state,
            replay.Transition(
                obs=jnp.asarray(obs),
                action=jnp.int32(action),
                reward=jnp.float32(reward),
                next_obs=jnp.asarray(next_obs),
                terminated=jnp.bool_(terminated),
            ),
        )
        if buffer.can_sample(buffer_state) and (step + 1) % block == 0:
            for update_key in [key] if block == 1 else jax.random.split(key, block):
                batch = buffer.sample(buffer_state, update_key)
                train_state, _ = dqn.update(train_state, batch, config)
    assert int(agent.train_state.update_step) == int(train_state.update_step)
    assert int(train_state.update_step) == {1: 21 - 6 + 1, 4: 4 * 4}[block]
    for got, want in zip(
        jax.tree.leaves(agent.train_state.params), jax.tree.leaves(train_state.params), strict=True
    ):
        np.testing.assert_allclose(got, want, rtol=1e-5, atol=1e-6)


def test_a_learners_state_is_a_snapshot_of_its_pending_block(trace):
    """`state()` mid-block holds the transitions so far; the steps after it do not change it
    (a checkpoint is what the learner was, whenever it is written)."""
    from otlpp_jax import dqn

    config = dqn.DQNConfig(
        hidden_sizes=(8,),
        batch_size=4,
        buffer_size=32,
        learning_starts=8,
        train_frequency=4,
        gradient_steps=4,
    )
    observations = trace["features"][:, list(task.SELECTED_FEATURES)][:4].astype(np.float32)
    agent = agents.LearnerAgent(jax.random.key(0), config)
    agent.observe(observations[0], 1, 0.5, observations[1], False, False, False, None)
    saved = agent.state()["pending"]
    kept = jax.tree.map(np.array, saved)
    agent.observe(observations[1], 2, 0.5, observations[2], False, False, False, None)
    jax.tree.map(np.testing.assert_array_equal, saved, kept)
    np.testing.assert_array_equal(kept.obs[0], observations[0])
    assert int(kept.action[0]) == 1 and int(agent.state()["pending"].action[1]) == 2


def test_learner_acts_as_dqn_act_with_a_key_per_decision(trace):
    """LearnerAgent's NumPy epsilon-greedy is `dqn.act` on its key folded with the decision's
    index, at that index's epsilon, with the network as the last update left it (across an
    exploration block's end, updates in between)."""
    from otlpp_jax import dqn

    config = dqn.DQNConfig(
        hidden_sizes=(8,), batch_size=4, buffer_size=32, learning_starts=4, exploration_steps=250
    )
    observations = trace["features"][:, list(task.SELECTED_FEATURES)].astype(np.float32)
    decisions = agents.EXPLORATION_BLOCK + 50
    assert len(observations) > decisions
    agent = agents.LearnerAgent(jax.random.key(7), config)
    explored = 0
    for i in range(decisions):
        key = jax.random.fold_in(agent.key, i)
        want = dqn.act(key, agent.train_state.params, observations[i], dqn.epsilon(i, config))
        assert agent.act(observations[i], None) == int(want), i
        explored += bool(dqn.exploration(key, dqn.epsilon(i, config), (), 11)[0])
        if i % 3 == 2:  # an update between decisions
            agent.observe(observations[i - 1], 0, 0.0, observations[i], False, False, False, key)
    assert 0.2 * decisions < explored < 0.8 * decisions  # both branches were compared
