"""A fake HFOEnvironment and server, for the faults CI cannot stage with a real server (it
dies mid-episode), and the untrained libraries the bridge's tests play. A module of its own:
`conftest` names clash across test directories."""

import os
from pathlib import Path

SERVER_DOWN = 5


class FakeHFO:
    """HFOEnvironment's API replaying recorded states and statuses (one per cycle); from
    cycle `down_at` on it answers SERVER_DOWN, as HFO does once its server is gone."""

    def __init__(self, features, statuses, down_at=None):
        self.states, self.statuses = features, statuses
        self.cycle, self.down_at = 0, down_at
        self.acts = []

    def getState(self):
        return self.states[self.cycle % len(self.states)]

    def act(self, command, *params):
        self.acts.append((command, params))

    def step(self):
        if self.down_at is not None and self.cycle >= self.down_at:
            return SERVER_DOWN
        status = int(self.statuses[self.cycle % len(self.statuses)])
        self.cycle += 1
        return status


class FakeServer:
    """What the validation loop needs of a `launcher.Server`."""

    def __init__(self, port):
        self.port, self.stopped = port, False

    def log_tail(self):
        return "fake server log"

    def stop(self):
        self.stopped = True


# What HFO's hfo/hfo.py does first: load the C library beside it.
LOADER = (
    "import ctypes, os\n"
    "ctypes.cdll.LoadLibrary(os.path.join(os.path.dirname(__file__), 'libhfo_c.so'))\n"
)


def partial_root(tmp_path, *present):
    """A fake HFO install under `tmp_path` holding only the `present` paths (a path ending
    in / is a folder; hfo/__init__.py loads the C library as HFO's does)."""
    root = tmp_path / "hfo"
    root.mkdir()
    for rel in present:
        if rel.endswith("/"):
            (root / rel).mkdir(parents=True)
            continue
        (root / rel).parent.mkdir(parents=True, exist_ok=True)
        (root / rel).write_text(LOADER if rel == "hfo/__init__.py" else "")
    return root


def recorded_trial():
    """One recorded real trial with base (features and statuses, its end included)."""
    import numpy as np

    from otlpp_jax import task

    with np.load(Path(__file__).parent / "data" / "trace.npz") as trace:
        rows = trace["teammate"] == "base"
        features, statuses = trace["next_features"][rows], trace["status"][rows]
    end = int(np.argmax(statuses != task.Status.IN_GAME))
    return features[: end + 1], statuses[: end + 1]


class DyingHFO(FakeHFO):
    """A fake whose whole process dies (os._exit) at cycle `die_at`, once: the first to get
    there leaves `marker`, later fakes play on."""

    def __init__(self, features, statuses, die_at, marker):
        super().__init__(features, statuses)
        self.die_at, self.marker = die_at, Path(marker)

    def step(self):
        if self.cycle == self.die_at and not self.marker.exists():
            self.marker.write_text("died")
            os._exit(1)
        return super().step()


def replay_connect(spec, port, seed, in_process):
    """`validate.launch`'s form: a fake server replaying `recorded_trial` every episode (a
    module-level function, so that spawned study workers can use it). With FAKE_DIE_AT,
    FAKE_DIE_IN and FAKE_DIE_MARKER set, the first run whose directory contains FAKE_DIE_IN
    to reach cycle FAKE_DIE_AT kills its worker."""
    from hfo_bridge.env import HFOEnv
    from hfo_bridge.link import LocalLink

    trial = recorded_trial()
    if os.environ.get("FAKE_DIE_AT") and os.environ["FAKE_DIE_IN"] in spec["out"]:
        fake = DyingHFO(*trial, int(os.environ["FAKE_DIE_AT"]), os.environ["FAKE_DIE_MARKER"])
    else:
        fake = FakeHFO(*trial)
    return FakeServer(9000), HFOEnv(LocalLink(fake))


def untrained_library(path, config, names):
    """Save a library of untrained entries named `names` at `path`: entry i's team model
    predicts the next state as the state plus i (so beliefs can tell them apart)."""
    import jax

    from otlpp_jax import dqn, library, team_model

    states = jax.numpy.zeros((4, config.num_features))
    lib = library.make(
        [dqn.init_params(jax.random.key(i), config) for i in range(len(names))],
        [team_model.fit(states, states + i) for i in range(len(names))],
        list(names),
    )
    library.save(path, lib, config)
    return path
