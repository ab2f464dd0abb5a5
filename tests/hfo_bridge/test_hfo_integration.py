"""Against a real HFO install (HFO_ROOT): servers start, agents play with each teammate,
servers killed mid-run are replaced, and every process, port and temporary folder is released.
Skipped (and reported so) without HFO_ROOT."""

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from hfo_bridge import launcher, validate
from hfo_bridge.env import HFOEnv
from otlpp_jax import task

pytestmark = pytest.mark.hfo
A = task.Action


def _processes_on(port):
    """Pids whose command line names this server port (bin/HFO, rcssserver, players)."""
    needles = (f"--port={port}".encode(), f"server::port={port}".encode(), f"-p {port}".encode())
    pids = []
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit():
            try:
                cmdline = (entry / "cmdline").read_bytes().replace(b"\0", b" ")
            except OSError:
                continue
            if any(n in cmdline for n in needles):
                pids.append(int(entry.name))
    return pids


def _assert_released(port, workdir):
    assert _processes_on(port) == []
    assert all(launcher.port_free(p) for p in range(port, port + launcher.PORTS_PER_SERVER))
    assert not Path(workdir).exists()


def _chase_and_shoot(features):
    return A.SHOOT if features[task.FEATURE_INDEX["able_to_kick"]] > 0 else A.GO_TO_BALL


@pytest.mark.parametrize("teammate", ["base", "helios"])
def test_agent_plays_with_each_teammate_and_everything_is_released(
    hfo_root, teammate, tmp_path, monkeypatch
):
    monkeypatch.chdir(tmp_path)
    server = launcher.Server(hfo_root, teammate, log_dir=tmp_path / "logs").start()
    port, workdir, pgid = server.port, server.workdir, server.process.pid
    try:
        env = HFOEnv.connect(server)
        statuses = []
        while len(statuses) < 3:
            _, _, terminated, truncated, info = env.step(_chase_and_shoot(env.features))
            assert info["hfo_features"].shape == (task.NUM_HFO_FEATURES,)
            if terminated or truncated:
                statuses.append(info["status"])
        env.close()
    finally:
        server.stop()
    assert all(s in [int(t) for t in task.TERMINAL_STATUSES] for s in statuses)
    assert "Starting game" in (tmp_path / "logs" / f"hfo-server-{port}.log").read_text()
    assert not launcher.group_alive(pgid)
    _assert_released(port, workdir)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["logs"]  # nothing stray in cwd


def _validate(hfo_root, lib, out, episodes, *extra, method="policy"):
    command = [
        sys.executable,
        "-m",
        "otlpp_jax.cli",
        "validate",
        "--hfo-root",
        str(hfo_root),
        "--library",
        str(lib),
        "--method",
        method,
        "--episodes",
        str(episodes),
        "--out",
        str(out),
        *extra,
    ]
    return subprocess.Popen(command, stdout=subprocess.PIPE, stderr=subprocess.STDOUT)


def _ports(out):
    return {r["port"] for r in validate.read_results(out).values()}


def test_killed_server_is_replaced_and_every_episode_counted_once(
    hfo_root, small_library, tmp_path
):
    out = tmp_path / "run"
    run = _validate(hfo_root, small_library, out, 8)
    deadline = time.monotonic() + 240
    while len(validate.read_results(out)) < 2:
        assert run.poll() is None and time.monotonic() < deadline
        time.sleep(0.2)
    (victim,) = _ports(out)
    for pid in _processes_on(victim):
        if b"rcssserver" in Path(f"/proc/{pid}/cmdline").read_bytes():
            os.kill(pid, signal.SIGKILL)
    output = run.communicate(timeout=300)[0].decode()
    assert run.returncode == 0, output
    results = (out / validate.RESULTS).read_text().splitlines()
    episodes = [json.loads(line)["episode"] for line in results]
    assert sorted(episodes) == list(range(8))  # once each, none lost
    # A new server started (its worker reuses the port) and every server is gone.
    starts = sum(p.read_text().count("Starting game") for p in (out / "logs").glob("hfo-server-*"))
    assert starts >= 2 and victim in _ports(out)
    for port in _ports(out):
        assert _processes_on(port) == []


def test_resume_and_workers(hfo_root, small_library, tmp_path):
    out = tmp_path / "run"
    first = _validate(hfo_root, small_library, out, 3)
    output = first.communicate(timeout=300)[0].decode()  # reads and closes its pipe
    assert first.returncode == 0, output
    again = _validate(hfo_root, small_library, out, 3)
    assert b"already holds a run" in again.communicate(timeout=60)[0]
    run = _validate(hfo_root, small_library, out, 9, "--resume", "--workers", "2")
    output = run.communicate(timeout=400)[0].decode()
    assert run.returncode == 0, output
    assert sorted(validate.read_results(out)) == list(range(9))
    assert len(_ports(out)) == 3  # the first run's server, then two workers
    summary = json.loads((out / "summary.json").read_text())
    assert summary["episodes"] == 9 and 0.0 <= summary["goal_ci95"][0] <= summary["goal_fraction"]
    for port in _ports(out):
        assert _processes_on(port) == []


def test_otlpp_learns_online_in_real_hfo_and_resumes_where_it_stopped(
    hfo_root, small_library, tmp_path
):
    out = tmp_path / "run"
    args = ("--identify-games", "1", "--checkpoint-every", "2")
    run = _validate(hfo_root, small_library, out, 10, *args, method="otlpp")
    deadline = time.monotonic() + 240
    while len(validate.read_results(out)) < 3:
        assert run.poll() is None and time.monotonic() < deadline
        time.sleep(0.2)
    run.send_signal(signal.SIGTERM)  # the run stops (its server too) mid-way
    run.communicate(timeout=60)
    stopped = len(validate.read_results(out))
    resumed = _validate(hfo_root, small_library, out, 10, *args, "--resume", method="otlpp")
    output = resumed.communicate(timeout=400)[0].decode()
    assert resumed.returncode == 0, output
    records = [r for _, r in sorted(validate.read_results(out).items())]
    # Records hold the agent after each episode: transfer follows the one identification game,
    # and the resumed learner goes on from its checkpoint (its step counter never restarts).
    assert len(records) == 10 and stopped < 10
    assert [r["phase"] for r in records] == ["learn"] * 10 and records[0]["env_steps"] == 0
    steps = [r["env_steps"] for r in records]
    assert steps == sorted(set(steps)) and records[-1]["updates"] > records[2]["updates"] > 0
    for port in _ports(out):
        assert _processes_on(port) == []


def test_overhead_measures_three_ways(hfo_root, small_library, tmp_path):
    from hfo_bridge import overhead

    result = overhead.measure(hfo_root, small_library, episodes=2, rounds=1, log_dir=tmp_path)
    (round_,) = result["rounds"]
    assert round_["live"]["cycles"] == round_["raw_precomputed"]["cycles"] > 0
    assert 0 < round_["live"]["policy_seconds"] < round_["live"]["seconds"]
    assert result["policy_us_per_decision"] > 0 and 0 < result["policy_share_of_live"] < 1
    assert round_["bridge_precomputed"]["cycles"] > 0
    assert all(rate > 0 for rate in result["cycles_per_second"].values())
    assert result["bridge_overhead"] < 1 and result["overhead_with_policy"] < 1
    assert list(tmp_path.glob("server-*.json")) == []  # every server stopped


def test_ray_local_cluster_fans_out_episodes(hfo_root, small_library, tmp_path):
    pytest.importorskip("ray")
    out = tmp_path / "run"
    run = _validate(hfo_root, small_library, out, 12, "--ray-address", "local")
    output = run.communicate(timeout=400)[0].decode()
    assert run.returncode == 0, output
    assert sorted(validate.read_results(out)) == list(range(12))
    assert len(_ports(out)) >= 2  # a server per task of up to 10 episodes (more on restarts)
    for port in _ports(out):
        assert _processes_on(port) == []


def test_real_hfo_still_agrees_with_the_committed_reference(hfo_root, tmp_path):
    """A fresh sample of one reference cell (scripted policy, base teammate): every outcome
    within three standard errors (or 0.05) of the committed file's (real HFO is noisy)."""
    from hfo_bridge.calibrate import play_hfo, reference_cell
    from surrogate import calibration, fidelity

    episodes = 150
    records = play_hfo(hfo_root, calibration.POLICIES["scripted"], episodes, out=tmp_path)
    fresh = reference_cell(records, "scripted")
    committed = fidelity.load_reference()["cells"]["base"]["scripted"]
    for outcome in fidelity.OUTCOMES:
        p = committed[outcome]
        bound = max(0.05, 3 * (p * (1 - p) / episodes) ** 0.5)
        assert abs(fresh[outcome] - p) <= bound, (outcome, fresh[outcome], p)


def test_shots_keep_the_ball_as_many_cycles_as_in_the_surrogate(hfo_root, tmp_path):
    """agent2d's smart kick: a full-speed shot from a ball at the feet takes 2-3 kicks, so
    the shooter keeps the ball that many cycles. An agent that goes for the ball and shoots:
    the share of its runs of kickable steps that last 3 cycles or more, in real HFO (50
    episodes, a standard error of about .07) and in the surrogate (200), within 0.2 (one-kick
    shots give 1; the old smart kick's two-kick shots .3 fewer). A median of some 30 runs
    flips between 2 and 3 on sampling alone."""
    import jax
    import numpy as np

    import surrogate
    from surrogate import calibration
    from surrogate.env import observe

    def long_share(kickable_by_episode):
        runs = [r for episode in kickable_by_episode for r in calibration.kickable_runs(episode)]
        return float(np.mean(np.asarray(runs) >= 3)), len(runs)

    real = []
    with launcher.Server(hfo_root, "base", log_dir=tmp_path / "logs") as server:
        env = HFOEnv.connect(server)
        for _ in range(50):
            episode, done = [], False
            while not done:
                episode.append(env.features[task.FEATURE_INDEX["able_to_kick"]] > 0)
                _, _, terminated, truncated, _ = env.step(A.SHOOT)
                done = terminated or truncated
            real.append(episode)
        env.close()

    sur_env, params = surrogate.make("agent2d")
    step = jax.jit(sur_env.step)
    simulated, key = [], jax.random.key(0)
    _, state = sur_env.reset(jax.random.key(1), params)
    for _ in range(200):
        episode, done = [], False
        while not done:
            key, sub = jax.random.split(key)
            episode.append(bool(observe(state)[1][task.FEATURE_INDEX["able_to_kick"]] > 0))
            _, state, _, terminated, truncated, _ = step(sub, state, A.SHOOT, params)
            done = bool(terminated | truncated)
        simulated.append(episode)

    (real_share, real_runs), (sim_share, sim_runs) = long_share(real), long_share(simulated)
    assert real_runs >= 30 and sim_runs >= 100
    assert real_share >= 0.3 and abs(real_share - sim_share) <= 0.2, (real_share, sim_share)


def test_calibrate_keeps_the_real_pairs_for_identification(hfo_root, tmp_path):
    """`otlpp calibrate --transitions`: the transitions file holds each episode's in-trial
    (s, s') in play order, s' of one pair the s of the next, as `identification.load` reads it."""
    from otlpp_jax import cli
    from surrogate import identification

    out = tmp_path / "cal"
    argv = ["calibrate", "--hfo-root", str(hfo_root), "--teammates", "base"]
    argv += ["--policies", "scripted", "--episodes", "3", "--workers", "1"]
    cli.main([*argv, "--transitions", "--out", str(out)])
    meta, cells = identification.load(out / "hfo_transitions.npz")
    assert "--transitions" in meta["command"]
    states, next_states, episodes = cells[("base", "scripted")]
    assert sorted(set(episodes.tolist())) == [0, 1, 2] and np.all(np.diff(episodes) >= 0)
    same = episodes[1:] == episodes[:-1]
    np.testing.assert_allclose(states[1:][same], next_states[:-1][same], atol=1e-3)
