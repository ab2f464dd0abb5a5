"""Validation runs in real HFO: play a method for N episodes, each appended to the run's
results file as it finishes, surviving server deaths and resuming after a crash.

A run directory holds `run.json` (what was asked), `results.jsonl` (one line per finished
episode, written with one append each, so concurrent workers and crashes lose nothing),
`report.md` and the servers' logs. A server that dies mid-episode is replaced and that
episode is played again; an episode is counted once (by its index) however often it ran.
Fixed policies and PLASTIC play in worker processes with HFO's client in-process (no process
hop per cycle; a worker whose server died is started again, PLASTIC's beliefs restored from
the results); `--workers K` runs K of them on distinct ports. Learners (OTLPP, from scratch)
play from this process with the client in a child, so their state survives a server death,
and checkpoint their whole state in `learner/` (orbax) every K episodes, so that `--resume`
continues the learner where it was. `--ray-address` fans the episodes out to a Ray cluster
(the `cluster` extra), one server per task.
"""

import dataclasses
import json
import math
import multiprocessing
import os
import sys
import time
from collections import Counter
from pathlib import Path

import jax
import numpy as np

from hfo_bridge import agents, launcher
from hfo_bridge.env import HFOEnv, ServerDown
from hfo_bridge.link import redirect_output, start_failure
from otlpp_jax import checkpoint, task
from otlpp_jax import library as library_lib

RESULTS = "results.jsonl"
RUN = "run.json"
GAME_LOGS = "game_logs"  # with --game-logs: a folder a server start (hfo_bridge.game_log)
RESUMABLE = ("episodes", "game_logs")  # what --resume may change
REPORT = "report.md"
LEARNER = "learner"  # the learner's checkpoints
REPLACED = "results-replaced.jsonl"  # records set aside on resume: their episodes ran again
CHECKPOINT_EVERY = 10  # episodes between learner checkpoints
LEARNER_VERSION = 2  # 2: the learner's state holds its block's pending transitions
LEARNERS = ("otlpp", "scratch")
FIXED = "fixed"  # a `surrogate.calibration` policy, played by `otlpp calibrate`
OUTCOMES = tuple(s.name for s in task.TERMINAL_STATUSES)
MAX_RESTARTS = 20


class RunError(ValueError):
    """Bad arguments or a run directory that does not match them."""


def load_library(path):
    """(library, config) for this task; RunError if missing, damaged or of other dimensions."""
    try:
        library, config = library_lib.load(path)
    except ValueError as error:
        raise RunError(f"--library {path}: {error}") from error
    want = (task.NUM_FEATURES, task.NUM_ACTIONS)
    if (config.num_features, config.num_actions) != want:
        raise RunError(
            f"--library {path} was trained for {config.num_features} features and "
            f"{config.num_actions} actions; HFO's task has {want[0]} and {want[1]}"
        )
    return library, config


def wilson_interval(successes, trials, z=1.959963984540054):
    """The 95% Wilson score interval of a binomial proportion."""
    if trials == 0:
        return (0.0, 1.0)
    p = successes / trials
    centre = (p + z * z / (2 * trials)) / (1 + z * z / trials)
    half = (
        z * math.sqrt(p * (1 - p) / trials + z * z / (4 * trials * trials)) / (1 + z * z / trials)
    )
    return (max(0.0, centre - half), min(1.0, centre + half))


def read_results(out):
    """Finished episodes by index (the first record of an index wins; a torn last line is
    ignored: it was being written when the process died)."""
    path = Path(out) / RESULTS
    records = {}
    if not path.exists():
        return records
    for line in path.read_text().splitlines():
        try:
            record = json.loads(line)
        except json.JSONDecodeError:
            continue
        records.setdefault(record["episode"], record)
    return records


def append_result(out, record):
    """Append one record as a single write (atomic for one line with O_APPEND)."""
    line = (json.dumps(record, sort_keys=True) + "\n").encode()
    fd = os.open(Path(out) / RESULTS, os.O_WRONLY | os.O_APPEND | os.O_CREAT, 0o644)
    try:
        os.write(fd, line)
        os.fsync(fd)
    finally:
        os.close(fd)


def make_agent(spec, library, config, resumed):
    """The agent of `spec["method"]` in its initial state, PLASTIC's beliefs resumed from the
    last record (learners resume from their checkpoint: `restore_learner`). A fixed policy
    records what the surrogate's fidelity compares (`agents.RecordingAgent`)."""
    key = jax.random.key(spec["seed"])
    method = spec["method"]
    if method == "policy":
        index = library.names.index(spec["policy"]) if spec.get("policy") else 0
        return agents.RecordingAgent(agents.PolicyAgent(library.policy(index)))
    if method == "plastic":
        return agents.PlasticAgent(library, beliefs=resumed.get("beliefs") if resumed else None)
    if method == "otlpp":
        return agents.OTLPPAgent(key, library, config, spec["identify_games"])
    return agents.LearnerAgent(key, config)


def agent_for(spec):
    """The agent a worker plays `spec` with: a calibration policy (method FIXED), or
    `make_agent` over the spec's library."""
    if spec["method"] == FIXED:
        from surrogate import calibration

        policy = calibration.POLICIES[spec["policy"]]
        return agents.RecordingAgent(
            agents.FunctionAgent(policy, spec["seed"]), spec.get("transitions", False)
        )
    library, config = load_library(spec["library"])
    done = read_results(spec["out"])
    return make_agent(spec, library, config, done[max(done)] if done else None)


def play_episode(env, agent, key):
    """Play the current trial to its end with `agent`: its outcome, length and speed.

    The next action is chosen before the agent observes the step that led to it, so what it
    learns from that step (a DQN or belief update, dispatched asynchronously by JAX) runs
    while the server simulates the next one instead of delaying it: acting lags learning by
    one step."""
    obs = env.observe()
    start = time.perf_counter()
    action = agent.act(obs, env.features)
    while True:
        key, sub = jax.random.split(key)
        next_obs, reward, terminated, truncated, info = env.step(action)
        done = terminated or truncated
        next_action = None if done else agent.act(next_obs, env.features)
        agent.observe(obs, action, reward, next_obs, terminated, truncated, done, key=sub)
        if done:
            break
        obs, action = next_obs, next_action
    return {
        "status": task.Status(info["status"]).name,
        "steps": info["episode_steps"],
        "cycles": info["episode_cycles"],
        "seconds": round(time.perf_counter() - start, 4),
    }, key


SEED_STRIDE = 100_003  # server seeds of consecutive run seeds stay apart (a prime)


def server_seed(spec, first_episode):
    """bin/HFO's --seed for a server whose first episode is `first_episode`: HFO places the
    players from its own generator seeded once, so servers of one run (its workers, its
    restarts) must not share a seed, or they replay the same trial starts (two workers
    seeded alike recorded 202 distinct starts in 400 episodes, 2026-12-22)."""
    return (spec["seed"] * SEED_STRIDE + first_episode) % 2**31


def launch(spec, port, seed, in_process=False, note=None):
    """A started server and an agent connected to it: (server, HFOEnv). With `note` (default:
    `in_process`) the server is noted in the logs, so that whoever outlives this process (HFO's
    client may `exit` it) can end the server (`launcher.reap`)."""
    server = launcher.Server(
        spec["hfo_root"],
        spec["teammate"],
        port=port,
        seed=seed,
        log_dir=Path(spec["out"]) / "logs",
        note=in_process if note is None else note,
        game_logs=Path(spec["out"]) / GAME_LOGS if spec.get("game_logs") else None,
    ).start()
    try:
        return server, HFOEnv.connect(server, in_process=in_process)
    except BaseException:
        server.stop()
        raise


def run_episodes(
    spec,
    episodes,
    port=None,
    agent=None,
    on_record=None,
    connect=launch,
    in_process=False,
    key=None,
    after_record=None,
    before_episode=None,
):
    """Play `episodes` (indices) on one server, replacing it (and the agent's process)
    whenever it dies; `before_episode(index)` is called before each try of an episode; each
    finished episode goes to the results file (or `on_record`), then to
    `after_record(record, key)` with the loop's key (`key`, or one from the seed).
    Returns the number of restarts. With `in_process` (HFO's client in this process) a
    server death ends the call with ServerDown instead: the caller must start afresh."""
    out = Path(spec["out"])
    if agent is None:
        agent = agent_for(spec)
    agent.warmup()
    on_record = on_record or (lambda record: append_result(out, record))
    key = jax.random.key(spec["seed"] + 1) if key is None else key
    pending = list(episodes)
    restarts, server, env = 0, None, None
    try:
        while pending:
            try:
                if server is None:
                    server, env = connect(spec, port, server_seed(spec, pending[0]), in_process)
                if before_episode is not None:
                    before_episode(pending[0])
                record, key = play_episode(env, agent, key)
            except (ServerDown, launcher.HFOError) as error:
                # A server that died, or failed to start (bin/HFO's trainer can time out
                # on a loaded machine): start another.
                if in_process:
                    env = None  # the client is unusable; the server is stopped below
                    raise
                restarts += 1
                agent.summary()  # the cut-short try's record (its per-trial sums) is dropped
                tail = server.log_tail() if server is not None else ""
                if restarts > MAX_RESTARTS:
                    raise launcher.HFOError(
                        f"the HFO server failed {restarts} times ({error}); last output:\n{tail}"
                    ) from None
                if env is not None:
                    env.close()
                if server is not None:
                    server.stop()
                server = env = None
                continue
            record.update(episode=pending.pop(0), port=server.port, **agent.summary())
            on_record(record)
            if after_record is not None:
                after_record(record, key)
    finally:
        if env is not None:
            env.close()
        if server is not None:
            server.stop()
    return restarts


def save_learner(out, agent, key, episodes, config):
    """Checkpoint `agent` (a learner) and the loop's `key` after its first `episodes`
    episodes (all recorded); orbax writes a temporary folder and renames it when complete."""
    state = {"agent": agent.state(), "key": jax.random.key_data(key)}
    meta = {
        **checkpoint.task_meta(config, LEARNER_VERSION),
        "episodes": episodes,
        "phase": agent.phase,
    }
    checkpoint.write(
        Path(out) / LEARNER, episodes, state, meta, what="learner", overwrite=True, max_to_keep=1
    )


def restore_learner(out, agent, config):
    """(loop key, episodes done) of the latest learner checkpoint in run `out`, restored into
    `agent`; RunError, changing nothing, when it is missing or damaged."""
    path = Path(out) / LEARNER
    if not path.exists():
        raise RunError(
            f"--resume: {out} holds recorded episodes but no learner checkpoint ({path}); "
            "the learner cannot continue: start a new run in another --out"
        )

    def abstract(meta, where):
        checkpoint.check_meta(
            meta,
            config,
            where,
            what="learner",
            version=LEARNER_VERSION,
            fields=(*checkpoint.TRAIN_STATE_FIELDS, "train_frequency"),  # the pending block's
        )
        key_shape = jax.eval_shape(jax.random.key_data, jax.random.key(0))
        return {"agent": agent.state_shape(meta["phase"]), "key": key_shape}

    try:
        state, meta = checkpoint.read(path, None, what="learner", abstract=abstract)
    except ValueError as error:
        raise RunError(
            f"--resume: {error}; nothing in {out} was changed (start a new run in another --out "
            "to learn afresh)"
        ) from error
    agent.restore(state["agent"])
    return jax.random.wrap_key_data(state["key"]), meta["episodes"]


def set_aside(out, first):
    """Move the records of episodes from `first` on (and torn lines) out of the results file
    into REPLACED: the learner that played them was not checkpointed, so they run again."""
    path = Path(out) / RESULTS
    if not path.exists():
        return
    keep, stale = [], []
    for line in path.read_text().splitlines():
        try:
            kept = json.loads(line)["episode"] < first
        except json.JSONDecodeError:
            kept = False
        (keep if kept else stale).append(line + "\n")
    if not stale:
        return
    with open(Path(out) / REPLACED, "a") as replaced:
        replaced.writelines(stale)
        replaced.flush()
        os.fsync(replaced.fileno())
    temporary = path.with_suffix(".tmp")
    with open(temporary, "w") as results:
        results.writelines(keep)
        results.flush()
        os.fsync(results.fileno())
    os.replace(temporary, path)


def run_learner(spec, port=None, connect=launch, checkpoint_every=CHECKPOINT_EVERY, schedule=None):
    """Play a learner's episodes in order from this process (it outlives servers),
    checkpointing it at the start, every `checkpoint_every` episodes and at the end; a run
    with recorded episodes continues from its latest checkpoint, the episodes recorded after
    it set aside and played again (a checkpoint per episode would cost about as much as
    the episode: a save of the paper's replay buffer takes 0.1-0.3 s). With `schedule` (each
    episode's kind, `agents.SnapshotAgent`) snapshot games are interleaved with learning."""
    out = Path(spec["out"])
    library, config = load_library(spec["library"])
    config = dataclasses.replace(config, **spec.get("dqn", {}))  # a study's learner settings
    agent = make_agent(spec, library, config, None)
    if schedule is not None:
        agent = agents.SnapshotAgent(agent, schedule)
    if read_results(out):
        key, first = restore_learner(out, agent, config)
    else:
        key, first = jax.random.key(spec["seed"] + 1), 0
        save_learner(out, agent, key, first, config)
    set_aside(out, first)

    def after_record(record, key):
        done = record["episode"] + 1
        if done % checkpoint_every == 0 or done == spec["episodes"]:
            save_learner(out, agent, key, done, config)

    episodes = range(first, spec["episodes"])
    return run_episodes(
        spec,
        episodes,
        port,
        agent,
        connect=connect,
        key=key,
        after_record=after_record,
        before_episode=None if schedule is None else agent.begin,
    )


SERVER_DIED = 3  # a worker's exit code after its server died


def _worker(started, spec, episodes, port):
    """One server and HFO's client in this process (no hop per cycle); ends after a death.
    Sets `started` first, so the parent can tell a child that failed while importing."""
    started.set()
    launcher.exit_on_sigterm()  # the parent ends workers with SIGTERM: stop their servers
    redirect_output(Path(spec["out"]) / "logs" / f"worker-{port}.log")
    try:
        run_episodes(spec, episodes, port=port, in_process=True)
    except (ServerDown, launcher.HFOError) as error:
        print(f"server on port {port} failed: {error}", file=sys.stderr)
        sys.exit(SERVER_DIED)


def run_workers(spec, remaining, workers, port=None):
    """K processes, K servers on distinct ports (the first on `port` if given); a process
    that dies (with its server) is started again on its episodes still missing."""
    context = multiprocessing.get_context("spawn")
    shares = [remaining[i::workers] for i in range(workers)]
    ports, used = [], set()
    if port is not None:
        ports.append(port)
        used.update(range(port, port + launcher.PORTS_PER_SERVER))
    while len(ports) < len(shares):
        free = launcher.find_free_port(avoid=used)
        used.update(range(free, free + launcher.PORTS_PER_SERVER))
        ports.append(free)
    procs = {}

    def start(share, port, tries):
        started = context.Event()
        proc = context.Process(target=_worker, args=(started, spec, share, port))
        proc.start()
        procs[port] = (proc, started, share, tries)

    for share, port in zip(shares, ports, strict=True):
        if share:
            start(share, port, 0)
    try:
        while procs:
            for port, (proc, started, share, tries) in list(procs.items()):
                proc.join(timeout=0.5)
                if proc.exitcode is None:
                    continue
                if not started.is_set():
                    raise start_failure(proc.exitcode)
                launcher.reap(Path(spec["out"]) / "logs", port)
                missing = [i for i in share if i not in read_results(spec["out"])]
                if not missing:
                    del procs[port]
                    continue
                if tries >= MAX_RESTARTS:
                    raise launcher.HFOError(
                        f"worker on port {port} failed {tries + 1} times; see "
                        f"{Path(spec['out']) / 'logs' / f'worker-{port}.log'}"
                    )
                start(missing, port, tries + 1)
    finally:
        for port, (proc, *_) in procs.items():
            if proc.is_alive():
                proc.terminate()
                proc.join(timeout=10)
            launcher.reap(Path(spec["out"]) / "logs", port)


def import_ray(needs=""):
    """The `ray` module, or an ImportError saying how to install it (and what else a cluster
    `needs`)."""
    try:
        import ray
    except ImportError as error:
        raise ImportError(
            "--ray-address needs Ray: pip install 'otlpp-jax[cluster]'; HFO must be installed "
            f"at the same --hfo-root on every node{needs}"
        ) from error
    return ray


def run_ray(spec, remaining, address, chunk=10):
    """Fan chunks of episodes out to a Ray cluster; each task owns one server for its life."""
    ray = import_ray()

    @ray.remote(num_cpus=2)
    def play_chunk(spec, episodes):
        records = []
        run_episodes(spec, episodes, on_record=records.append)
        return records

    ray.init(address=address)
    futures = [
        play_chunk.remote(spec, remaining[i : i + chunk]) for i in range(0, len(remaining), chunk)
    ]
    done = read_results(spec["out"])
    while futures:
        ready, futures = ray.wait(futures)
        for record in ray.get(ready[0]):
            if record["episode"] not in done:
                append_result(spec["out"], record)
                done[record["episode"]] = record


def prepare(args):
    """Check everything before any server starts; the run spec and the episodes left."""
    root = launcher.check_root(args.hfo_root)
    launcher.check_teammate(args.teammate, root)
    launcher.load_hfo_module(root)  # fails early if libhfo_c.so cannot load
    if args.method not in agents.METHODS:
        raise RunError(f"unknown --method {args.method!r}; valid: {', '.join(agents.METHODS)}")
    if args.episodes <= 0:
        raise RunError(f"--episodes must be positive, got {args.episodes}")
    if args.workers < 1:
        raise RunError(f"--workers must be >= 1, got {args.workers}")
    if args.method in LEARNERS and (args.workers > 1 or args.ray_address):
        raise RunError(
            f"--method {args.method} learns online from one stream of episodes: use --workers 1 "
            "and no --ray-address"
        )
    if args.checkpoint_every < 1:
        raise RunError(f"--checkpoint-every must be >= 1, got {args.checkpoint_every}")
    if args.port is not None:
        launcher.check_ports(args.port)
    library, _ = load_library(args.library)
    if args.policy is not None and args.policy not in library.names:
        raise RunError(f"--policy {args.policy!r} is not in the library; valid: {library.names}")
    out = Path(args.out)
    spec = {
        "hfo_root": str(root),
        "teammate": args.teammate,
        "library": str(Path(args.library).resolve()),
        "method": args.method,
        "policy": args.policy,
        "episodes": args.episodes,
        "seed": args.seed,
        "identify_games": args.identify_games,
        "out": str(out.resolve()),
        **({"game_logs": True} if args.game_logs else {}),
    }
    return spec, open_run(spec, args.resume)


def open_run(spec, resume):
    """Write `spec` as the run in `spec["out"]`, or check it against the run already there
    (only with `resume`; only RESUMABLE keys may change); the episode indices still to play."""
    out = Path(spec["out"])
    if (out / RUN).exists():
        if not resume:
            raise RunError(f"{out} already holds a run; pass --resume to continue it")
        saved = json.loads((out / RUN).read_text())
        changed = {
            k: (saved.get(k), v)
            for k, v in spec.items()
            if k not in RESUMABLE and saved.get(k) != v
        }
        if changed:
            raise RunError(f"--resume with different settings than {out / RUN}: {changed}")
    elif resume:
        raise RunError(f"--resume: no run to continue in {out}")
    (out / "logs").mkdir(parents=True, exist_ok=True)
    (out / RUN).write_text(json.dumps(spec, indent=2) + "\n")
    done = read_results(out)
    return [i for i in range(spec["episodes"]) if i not in done]


def summarize(records, wall_seconds=None):
    """Goal fraction with its 95% interval, outcome distribution, steps/s."""
    records = list(records)
    n = len(records)
    counts = Counter(r["status"] for r in records)
    goals = counts.get("GOAL", 0)
    steps = sum(r["steps"] for r in records)
    seconds = sum(r["seconds"] for r in records)
    summary = {
        "episodes": n,
        "goals": goals,
        "goal_fraction": goals / n if n else 0.0,
        "goal_ci95": wilson_interval(goals, n),
        "outcomes": {o: counts.get(o, 0) / n if n else 0.0 for o in OUTCOMES},
        "steps_per_episode": steps / n if n else 0.0,
        "cycles_per_episode": float(np.mean([r["cycles"] for r in records])) if n else 0.0,
        "steps_per_second": steps / seconds if seconds else 0.0,
        "servers": len({r.get("port") for r in records}),
    }
    if wall_seconds:
        summary["wall_seconds"] = wall_seconds
    return summary


def report(spec, summary):
    """The run's report as Markdown."""
    lo, hi = summary["goal_ci95"]
    lines = [
        f"# Validation in real HFO: {spec['method']} with {spec['teammate']}",
        "",
        f"- library: `{spec['library']}`; episodes: {summary['episodes']} of {spec['episodes']}",
        f"- goal fraction: **{summary['goal_fraction']:.3f}** (95% Wilson CI {lo:.3f}-{hi:.3f})",
        f"- steps per episode {summary['steps_per_episode']:.1f}, cycles per episode "
        f"{summary['cycles_per_episode']:.1f}, steps per second {summary['steps_per_second']:.0f}",
        "",
        "| outcome | fraction |",
        "|---|---|",
        *(f"| {o} | {f:.3f} |" for o, f in summary["outcomes"].items()),
        "",
    ]
    return "\n".join(lines)


def validate(args):
    """`otlpp validate`: check, play the missing episodes, write and print the report."""
    spec, remaining = prepare(args)
    start = time.perf_counter()
    if remaining:
        if args.ray_address:
            run_ray(spec, remaining, args.ray_address)
        elif args.method in LEARNERS:
            run_learner(spec, port=args.port, checkpoint_every=args.checkpoint_every)
        else:
            run_workers(spec, remaining, args.workers, port=args.port)
    records = [r for i, r in sorted(read_results(spec["out"]).items()) if i < spec["episodes"]]
    summary = summarize(records, time.perf_counter() - start)
    text = report(spec, summary)
    Path(spec["out"], REPORT).write_text(text)
    Path(spec["out"], "summary.json").write_text(json.dumps(summary, indent=2) + "\n")
    print(text)
    return summary
