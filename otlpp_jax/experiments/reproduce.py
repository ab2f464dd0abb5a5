"""`otlpp reproduce`: the paper's protocol (Results section) on the surrogate, end to end.

Four stages, each made of units that finish once (a unit's rows land in `units/`) and are
skipped when a run resumes:

1. `library`: LearnAboutPriorTeammate (Fig. 1) for each teammate, one seed -> `library/`;
2. `cross_play`: every library policy, greedy, with every teammate (not in the paper), and
   the fixed reference policies of `surrogate.calibration` with each;
3. `identification`: PLASTIC-Policy with the full library, belief trajectories per seed;
4. `methods`: for each teammate, its entry left out of the library (unseen teammates use all
   of it): PLASTIC-Policy, OTLPP (Fig. 3) and the from-scratch DQN, seeds on a vmapped (and
   sharded) axis, a snapshot scored over `eval_games` greedy games every `snapshot_every`
   steps (the paper: 200 games).

Long units are chunked scans, one chunk per snapshot; each chunk ends with an orbax checkpoint
under `resume/`, so an interrupted run continues where it stopped and gives the same numbers
as an uninterrupted one. Every program is compiled once per run shape (env params and
libraries are arguments), whichever teammate it serves.
"""

import dataclasses
import functools
import shutil

import jax
import jax.numpy as jnp
import numpy as np
from tqdm.auto import tqdm

import surrogate
from otlpp_jax import beliefs as beliefs_lib
from otlpp_jax import checkpoint, loop, otlpp, plastic, team_model
from otlpp_jax import library as library_lib
from otlpp_jax.experiments import report, sharding
from otlpp_jax.experiments import run_dir as run_dir_lib
from otlpp_jax.experiments.config import TEAMMATES, ExperimentConfig
from surrogate import calibration

METHODS = ("plastic", "otlpp", "scratch")
ENV = surrogate.HalfField2v2()
# Fixed agent policies scored beside the library's in the cross-play table: the teammate
# alone, and an agent2d-like rule that learns nothing (real HFO's figures: README).
REFERENCE_POLICIES = ("noop", "scripted")


@dataclasses.dataclass(frozen=True)
class Teammate:
    """A teammate of the study: a named library style or an unseen random one."""

    name: str
    in_library: bool
    env_params: surrogate.EnvParams


def as_arrays(tree):
    """Every leaf as a strongly typed array (Python floats and float32 leaves then share one
    compilation: named styles hold floats, random styles float32 arrays)."""
    return jax.tree.map(lambda x: jnp.array(x, dtype=jnp.asarray(x).dtype), tree)


def roster(config: ExperimentConfig):
    """The library's teammates, then `config.unseen` random styles (`unseen-k`)."""
    named = [Teammate(n, True, as_arrays(surrogate.make(n)[1])) for n in config.teammates]
    unseen_key = jax.random.fold_in(jax.random.key(config.seed), 3)
    unseen = [
        Teammate(
            f"unseen-{k}",
            False,
            as_arrays(
                surrogate.EnvParams(style=surrogate.random_style(jax.random.fold_in(unseen_key, k)))
            ),
        )
        for k in range(config.unseen)
    ]
    return named + unseen


def summarize(metrics: loop.StepMetrics):
    """A chunk's per-step metrics as a few numbers (games ended, goals, mean TD loss)."""
    return {
        "games": jnp.sum(metrics.done.astype(jnp.int32)),
        "goals": jnp.sum(metrics.goal.astype(jnp.int32)),
        "loss": jnp.mean(metrics.loss),
    }


class Programs:
    """The run's jitted programs; env params and libraries are arguments, so each compiles
    once per shape (number of seeds, library size) whichever teammate it serves."""

    def __init__(self, config: ExperimentConfig):
        self.otlpp_config = otlpp.OTLPPConfig(
            dqn=config.dqn,
            identify_games=config.identify_games,
            belief_threshold=config.belief_threshold,
            eta=config.eta,
            sigma=config.sigma,
        )
        learner, chunk = self.otlpp_config.learner, config.snapshot_every
        self.example = example = as_arrays(surrogate.make(TEAMMATES[0])[1])

        def learn(state, env_params, record=False):
            step = loop.make_step(learner, ENV, env_params, actor="dqn", record=record)
            state, metrics = loop.scan(step, state, chunk)
            data = (metrics.obs, metrics.next_obs) if record else ()
            return state, summarize(metrics), data

        def act(state, env_params, library):
            step = plastic.make_step(config, ENV, env_params, library)
            state, metrics = loop.scan(step, state, chunk)
            return state, summarize(metrics), ()

        def act_start(key, env_params, library):
            return loop.init(key, ENV, env_params, beliefs=beliefs_lib.uniform(len(library)))

        def trajectory(key, env_params, library):
            state = act_start(key, env_params, library)
            step = plastic.make_step(config, ENV, env_params, library)
            _, metrics = loop.scan(step, state, config.identification_steps)
            return metrics.beliefs, metrics.done

        def learner_start(key, env_params):
            return loop.init_learner(key, learner, ENV, env_params)

        seeds = functools.partial(jax.vmap, in_axes=(0, None, None))
        self.library_start = jax.jit(jax.vmap(learner_start))
        self.library_chunk = jax.jit(jax.vmap(functools.partial(learn, record=True)))
        self.scratch_start = jax.jit(jax.vmap(learner_start, in_axes=(0, None)))
        self.learn_chunk = jax.jit(jax.vmap(learn, in_axes=(0, None)))
        self.plastic_start = jax.jit(seeds(act_start))
        self.plastic_chunk = jax.jit(seeds(act))
        self.trajectory = jax.jit(seeds(trajectory))
        self.evaluate = jax.jit(
            jax.vmap(
                loop.make_evaluate(ENV, example, config.eval_games, config.eval_envs),
                in_axes=(0, 0, 0),
            )
        )
        self._otlpp_start = {}

    def otlpp_start(self, library):
        """OTLPP's identify-and-transfer (`otlpp.make_start`), vmapped over seeds, one compile
        per library size (the library is checked eagerly, then passed as an argument)."""
        size = len(library)
        if size not in self._otlpp_start:
            start = otlpp.make_start(self.otlpp_config, ENV, self.example, library)
            self._otlpp_start[size] = jax.jit(jax.vmap(start, in_axes=(0, None, None)))
        return self._otlpp_start[size]


def anonymous(library):
    """`library` with its names replaced by positions: names are static pytree data, so
    passing two libraries of one size but other names to a program would compile it twice."""
    return library.replace(names=tuple(str(i) for i in range(len(library))))


@functools.lru_cache(maxsize=4)
def programs_for(key: ExperimentConfig):
    return Programs(key)


def programs(config: ExperimentConfig):
    """Programs shared by every run whose compiled shapes match `config`'s (a cache, so a
    resumed or repeated run in one process compiles nothing new)."""
    return programs_for(
        dataclasses.replace(
            config,
            preset="paper",
            teammates=TEAMMATES,
            unseen=0,
            seeds=1,
            seed=0,
            library_timesteps=config.snapshot_every,
            team_model_size=None,
            learn_timesteps=config.snapshot_every,
        )
    )


# --- chunked, resumable units ------------------------------------------------------------


def is_key(x):
    return jax.dtypes.issubdtype(x.dtype, jax.dtypes.prng_key)


def saveable(tree):
    """PRNG keys as their raw uint32 data (what orbax can store)."""
    return jax.tree.map(lambda x: jax.random.key_data(x) if is_key(x) else x, tree)


def unsaveable(tree, like):
    return jax.tree.map(lambda x, k: jax.random.wrap_key_data(x) if is_key(k) else x, tree, like)


class Unit:
    """One resumable piece of a stage: `start()` a carry, then `chunk(carry)` `num_chunks`
    times; after the start and after every chunk, `score(carry, index, summary)` makes rows
    and an orbax checkpoint of (carry, rows) is written under `resume/<stage>/<name>`."""

    def __init__(self, run, stage, name, start, chunk, score, num_chunks, sharding):
        self.run, self.stage, self.name = run, stage, name
        self.start, self.chunk, self.score = start, chunk, score
        self.num_chunks, self.sharding = num_chunks, sharding
        self.resume_path = run / "resume" / stage / name

    def place(self, carry):
        """`carry` laid out as a restored one is (jit may hand back an equivalent but unequal
        sharding, and a program compiles anew for every distinct input sharding)."""
        return jax.device_put(carry, self.sharding)

    def restore(self):
        """(carry, rows, chunks done) from the latest checkpoint, or None."""
        if not self.resume_path.exists():
            return None
        like = jax.eval_shape(self.start)
        specs = jax.tree.map(
            lambda s: jax.ShapeDtypeStruct(s.shape, s.dtype, sharding=self.sharding),
            jax.eval_shape(saveable, like),
        )
        state, meta = checkpoint.read(
            self.resume_path, None, what="chunk", abstract=lambda meta, path: specs
        )
        return unsaveable(state, like), meta["rows"], meta["chunks"]

    def save(self, carry, rows, chunks):
        meta = {"rows": rows, "chunks": chunks}
        checkpoint.write(
            self.resume_path, chunks, saveable(carry), meta, what="chunk", max_to_keep=1
        )

    def run_to_end(self, progress, steps_per_chunk, on_chunk=None):
        """The unit's rows and final carry (None when it had finished before)."""
        rows = self.run.finished(self.stage, self.name)
        if rows is not None:
            progress.update(steps_per_chunk * self.num_chunks)
            return rows, None
        restored = self.restore()
        if restored is None:
            carry = self.place(self.start())
            rows, done = self.score(carry, 0, None), 0
            self.save(carry, rows, done)
        else:
            carry, rows, done = restored
            progress.update(steps_per_chunk * done)
        for index in range(done, self.num_chunks):
            carry, summary = self.chunk(carry)
            carry = self.place(carry)
            rows = rows + self.score(carry, index + 1, summary)
            self.save(carry, rows, index + 1)
            progress.update(steps_per_chunk)
            progress.set_postfix_str(postfix(self.stage, self.name, rows), refresh=False)
            if on_chunk is not None:
                on_chunk(self.stage, self.name, index + 1)
        return rows, carry

    def finish(self, rows):
        self.run.finish(self.stage, self.name, rows)
        shutil.rmtree(self.resume_path, ignore_errors=True)


def postfix(stage, name, rows):
    last = rows[-1]
    text = f"{stage}/{name} episodes {last.get('train_games', 0)}"
    if last.get("goal_fraction") is not None:
        text += f" goal fraction {last['goal_fraction']:.2f}"
    return text


# --- the stages ------------------------------------------------------------------------


def learn_library(config, run, progs, progress, on_chunk):
    """LearnAboutPriorTeammate (Fig. 1) for every teammate at once (vmapped over teammates):
    `library/` and the training rows. Each chunk's recorded (s, s') go to `resume/`."""
    mates = roster(config)[: len(config.teammates)]
    root = jax.random.fold_in(jax.random.key(config.seed), 0)
    keys = [jax.random.split(jax.random.fold_in(root, i)) for i in range(len(mates))]
    device = jax.sharding.SingleDeviceSharding(jax.devices()[0])
    train_keys = jax.device_put(jnp.stack([k[0] for k in keys]), device)
    env_params = jax.device_put(stack([m.env_params for m in mates]), device)
    data_path = run / "resume" / "library-data"

    def chunk(carry):
        states, summary, (obs, next_obs) = progs.library_chunk(carry, env_params)
        done = int(states.step[0]) // config.snapshot_every
        data_path.mkdir(parents=True, exist_ok=True)
        np.savez(data_path / f"{done:06d}.npz", obs=np.asarray(obs), next_obs=np.asarray(next_obs))
        return states, summary

    def score(carry, index, summary):
        if summary is None:
            return []
        step = index * config.snapshot_every
        return [
            training_row(mate, step, jax.tree.map(lambda x, i=i: x[i], summary))
            for i, mate in enumerate(mates)
        ]

    unit = Unit(
        run,
        "library",
        "entries",
        functools.partial(progs.library_start, train_keys, env_params),
        chunk,
        score,
        config.library_timesteps // config.snapshot_every,
        device,
    )
    rows, carry = unit.run_to_end(progress, config.snapshot_every * len(mates), on_chunk)
    if carry is not None:
        recorded = [np.load(f) for f in sorted(data_path.glob("*.npz"))[: unit.num_chunks]]
        obs = np.concatenate([r["obs"] for r in recorded], axis=1)
        next_obs = np.concatenate([r["next_obs"] for r in recorded], axis=1)
        models = [
            team_model.fit(obs[i], next_obs[i], max_size=config.team_model_size, key=keys[i][1])
            for i in range(len(mates))
        ]
        params = [
            jax.tree.map(lambda x, i=i: x[i], carry.train_state.params) for i in range(len(mates))
        ]
        library = library_lib.make(params, models, config.teammates)
        shutil.rmtree(run / "library", ignore_errors=True)
        library_lib.save(run / "library", library, config.dqn)
        unit.finish(rows)
        shutil.rmtree(data_path, ignore_errors=True)
    library = library_lib.load(run / "library", config.dqn)[0]
    plastic.check_library(library, config.dqn, ENV)
    return library


def training_row(mate, step, summary):
    """One library entry's training episodes (epsilon-greedy) in the chunk ending at `step`."""
    return {
        "teammate": mate.name,
        "step": step,
        "train_games": int(summary["games"]),
        "train_goals": int(summary["goals"]),
        "loss": float(summary["loss"]),
    }


def cross_play(config, run, progs, library, seed_sharding):
    """Goal fraction of library policy i (greedy) with teammate j over `eval_games` games, for
    every i, j; the cells are packed `seeds` at a time into the methods' evaluation program
    (its batch slots carry their own teammate). Then each REFERENCE_POLICIES row: how much a
    policy that learns nothing gets with each teammate, the yardstick for the learned rows."""
    rows = run.finished("cross_play", "matrix")
    if rows is not None:
        return rows
    mates = roster(config)[: len(config.teammates)]
    cells = [(i, j) for j in range(len(mates)) for i in range(len(library))]
    keys = jax.random.split(jax.random.fold_in(jax.random.key(config.seed), 1), len(cells))
    rows = []
    for start in range(0, len(cells), config.seeds):
        batch = cells[start : start + config.seeds]
        slots = [start + min(k, len(batch) - 1) for k in range(config.seeds)]
        policies = jnp.asarray([cells[slot][0] for slot in slots])
        params = library.policy(policies)
        env_params = stack([mates[cells[slot][1]].env_params for slot in slots])
        slot_keys = keys[jnp.asarray(slots)]
        result = progs.evaluate(*sharding.shard((slot_keys, params, env_params), seed_sharding))
        for k, (i, j) in enumerate(batch):
            rows.append(
                {
                    "policy": library.names[i],
                    "teammate": mates[j].name,
                    "goal_fraction": float(result.goal_fraction[k]),
                    "games": int(result.games[k]),
                }
            )
    for policy in REFERENCE_POLICIES:
        for mate in mates:
            result = calibration.outcomes(
                ENV, mate.env_params, policy, num_episodes=config.eval_games, seed=config.seed
            )
            rows.append(
                {
                    "policy": policy,
                    "teammate": mate.name,
                    "goal_fraction": result["goal"],
                    "games": result["episodes"],
                }
            )
    run.finish("cross_play", "matrix", rows)
    return rows


def per_seed(key, seeds):
    """One key per seed, `fold_in(key, seed)`: seed s gets the same key however many seeds
    the run has, so a sweep can be extended with more seeds."""
    return jax.vmap(jax.random.fold_in, in_axes=(None, 0))(key, jnp.arange(seeds))


def stack(trees):
    """Pytrees stacked on a new leading axis."""
    return jax.tree.map(lambda *xs: jnp.stack(xs), *trees)


def broadcast(tree, size):
    """A pytree repeated `size` times on a new leading axis (one env params per seed)."""
    return jax.tree.map(lambda x: jnp.broadcast_to(x, (size, *jnp.shape(x))), tree)


def identification(config, run, progs, library, seed_sharding, progress):
    """PLASTIC-Policy with the full library, per in-library teammate and seed: what it picks
    when OTLPP would stop (after `identify_games` games or at `belief_threshold`), and after
    how many steps its pick settles on the true teammate. Belief trajectories -> beliefs.npz."""
    root = jax.random.fold_in(jax.random.key(config.seed), 2)
    trajectories = {}
    for index, mate in enumerate(roster(config)[: len(config.teammates)]):
        rows = run.finished("identification", mate.name)
        npz = run / "units" / "identification" / f"{mate.name}.npz"
        if rows is None:
            keys = sharding.shard(
                per_seed(jax.random.fold_in(root, index), config.seeds), seed_sharding
            )
            beliefs, done = progs.trajectory(
                keys,
                sharding.replicate(mate.env_params, seed_sharding),
                sharding.replicate(anonymous(library), seed_sharding),
            )
            beliefs, done = np.asarray(beliefs), np.asarray(done)
            rows = [
                identification_row(
                    config, library.names, mate.name, seed, beliefs[seed], done[seed]
                )
                for seed in range(config.seeds)
            ]
            npz.parent.mkdir(parents=True, exist_ok=True)
            np.savez(npz, beliefs=beliefs, done=done)
            run.finish("identification", mate.name, rows)
        progress.update(config.identification_steps * config.seeds)
        trajectories[mate.name] = np.load(npz)["beliefs"]
    return trajectories


def identification_row(config, names, truth, seed, beliefs, done):
    """One seed's identification: pick at OTLPP's stopping step, steps until it settles."""
    games = np.cumsum(done)
    stop = np.flatnonzero(games >= config.identify_games)
    if config.belief_threshold is not None:
        stop = np.union1d(stop, np.flatnonzero(beliefs.max(axis=-1) >= config.belief_threshold))
    stop_index = int(stop[0]) if stop.size else len(done) - 1
    picks = beliefs.argmax(axis=-1)
    true_index = names.index(truth)
    wrong = np.flatnonzero(picks != true_index)
    settled = None if picks[-1] != true_index else (int(wrong[-1]) + 2 if wrong.size else 1)
    return {
        "teammate": truth,
        "case": "in_library",
        "seed": seed,
        "picked": names[int(picks[stop_index])],
        "correct": bool(picks[stop_index] == true_index),
        "identify_steps": stop_index + 1,
        "identify_games": int(games[stop_index]),
        "steps_to_settle": settled,
        "final_belief_in_truth": float(beliefs[-1, true_index]),
    }


def run_methods(config, run, progs, library, seed_sharding, progress, on_chunk):
    """PLASTIC-Policy, OTLPP and from-scratch with every teammate (left out of the library)."""
    root = jax.random.fold_in(jax.random.key(config.seed), 4)
    rows = []
    for target, mate in enumerate(roster(config)):
        names = [n for n in library.names if n != mate.name]
        known = library_lib.select(library, names) if mate.in_library else library
        env_params = sharding.replicate(mate.env_params, seed_sharding)
        known = sharding.replicate(anonymous(known), seed_sharding)
        for m, method in enumerate(METHODS):
            run_key, eval_key = jax.random.split(
                jax.random.fold_in(jax.random.fold_in(root, m), target)
            )
            keys = sharding.shard(per_seed(run_key, config.seeds), seed_sharding)
            unit = method_unit(
                config,
                run,
                progs,
                method,
                mate,
                env_params=env_params,
                known=known,
                names=names,
                keys=keys,
                eval_key=eval_key,
                seed_sharding=seed_sharding,
            )
            unit_rows, carry = unit.run_to_end(
                progress, config.snapshot_every * config.seeds, on_chunk
            )
            if carry is not None:
                if method != "plastic":
                    path = run / "checkpoints" / method / mate.name
                    checkpoint.save(
                        path,
                        jax.device_get(carry[0].train_state),
                        progs.otlpp_config.learner,
                        config.learn_timesteps,
                        extra_meta={"teammate": mate.name, "method": method},
                        overwrite=True,
                    )
                unit.finish(unit_rows)
            rows.extend(unit_rows)
    return rows


def method_unit(
    config, run, progs, method, mate, *, env_params, known, names, keys, eval_key, seed_sharding
):
    """The Unit of one method with one teammate; its carry is (loop state, identification)."""
    seed_params = sharding.shard(broadcast(mate.env_params, config.seeds), seed_sharding)
    if method == "otlpp":
        start = functools.partial(progs.otlpp_start(known), keys, env_params, known)
    elif method == "scratch":

        def start():
            return progs.scratch_start(keys, env_params), None

    else:

        def start():
            return progs.plastic_start(keys, env_params, known), None

    def chunk(carry):
        state, identified = carry
        if method == "plastic":
            state, summary, _ = progs.plastic_chunk(state, env_params, known)
        else:
            state, summary, _ = progs.learn_chunk(state, env_params)
        return (state, identified), summary

    def score(carry, index, summary):
        state, identified = carry
        if method == "plastic":
            chosen = jax.vmap(beliefs_lib.select_policy)(state.beliefs)
            params = known.policy(chosen)
        else:
            params = state.train_state.params
        eval_keys = sharding.shard(
            per_seed(jax.random.fold_in(eval_key, index), config.seeds), seed_sharding
        )
        result = progs.evaluate(eval_keys, params, seed_params)
        rows = []
        for seed in range(config.seeds):
            row = {
                "method": method,
                "teammate": mate.name,
                "in_library": mate.in_library,
                "seed": seed,
                "snapshot": index,
                "step": index * config.snapshot_every,
                "goal_fraction": float(result.goal_fraction[seed]),
                "goals": int(result.goals[seed]),
                "games": int(result.games[seed]),
                "train_games": 0 if summary is None else int(summary["games"][seed]),
                "train_goals": 0 if summary is None else int(summary["goals"][seed]),
                "identified": None,
                "identify_steps": None,
            }
            if method == "otlpp":
                row["identified"] = names[int(identified.policy[seed])]
                row["identify_steps"] = int(identified.steps[seed])
            elif method == "plastic":
                row["identified"] = names[int(chosen[seed])]
            rows.append(row)
        return rows

    return Unit(
        run,
        f"methods/{method}",
        mate.name,
        start,
        chunk,
        score,
        config.learn_timesteps // config.snapshot_every,
        seed_sharding,
    )


def total_steps(config):
    """Env steps of the whole run, summed over seeds (the progress bar's total)."""
    teammates = len(config.teammates) + config.unseen
    return (
        len(config.teammates)
        * (config.library_timesteps + config.identification_steps * config.seeds)
        + teammates * len(METHODS) * config.learn_timesteps * config.seeds
    )


STAGES = ("library", "cross_play", "identification", "methods")


def run(
    config: ExperimentConfig,
    out,
    resume=False,
    force=False,
    progress=True,
    on_chunk=None,
    stop_after="methods",
):
    """Run (or resume) the whole protocol into the directory `out`; returns its RunDir.

    Bad configs and run directories raise ValueError before anything is compiled. `on_chunk`
    (stage, unit, chunks done) is called after every checkpoint (tests interrupt with it).
    `stop_after` a stage of STAGES ends the run there (e.g. "library": a library for the
    bridge), to be continued with `resume`; the report is written after "methods" only.
    """
    if not isinstance(config, ExperimentConfig):
        raise ValueError(f"config must be an ExperimentConfig; got {type(config).__name__}")
    if stop_after not in STAGES:
        raise ValueError(f"unknown stage {stop_after!r} to stop after; valid: {', '.join(STAGES)}")
    run = run_dir_lib.prepare(out, config, resume=resume, force=force)
    seed_sharding = sharding.seed_sharding(config.seeds)
    progs = programs(config)
    bar = tqdm(total=total_steps(config), unit="step", unit_scale=True, disable=not progress)
    with bar:
        library = learn_library(config, run, progs, bar, on_chunk)
        if stop_after == "library":
            return run
        crossed = cross_play(config, run, progs, library, seed_sharding)
        if stop_after == "cross_play":
            return run
        trajectories = identification(config, run, progs, library, seed_sharding, bar)
        if stop_after == "identification":
            return run
        rows = run_methods(config, run, progs, library, seed_sharding, bar, on_chunk)
    shutil.rmtree(run / "resume", ignore_errors=True)
    write_results(config, run, rows, crossed, trajectories)
    return run


def write_results(config, run, rows, crossed, trajectories):
    """The run's tables, belief trajectories, report and figures."""
    run.write_table("metrics", rows)
    run.write_table("library_training", run.rows("library"))
    run.write_table("cross_play", crossed)
    picks = [
        {
            "teammate": r["teammate"],
            "case": "left_out" if r["in_library"] else "unseen",
            "seed": r["seed"],
            "picked": r["identified"],
            "correct": None,
            "identify_steps": r["identify_steps"],
            "identify_games": config.identify_games,
            "steps_to_settle": None,
            "final_belief_in_truth": None,
        }
        for r in rows
        if r["method"] == "otlpp" and r["snapshot"] == 0
    ]
    run.write_table("identification", run.rows("identification") + picks)
    np.savez(run / "beliefs.npz", names=np.asarray(config.teammates), **trajectories)
    report.write(config, run)
