"""Start and stop a real HFO server (`bin/HFO`) for the paper's 2v2 setting.

One agent and one NPC teammate on offense (`base` or `helios`), two base NPC defenders (goalie
and defender), headless, synchronous, `--fullstate`. The server runs in its own process group
and a temporary working directory (its stray config and log folders land there), its output
goes to a log file in the run directory, and `stop` ends the whole group whatever happened.
"""

import contextlib
import importlib.util
import json
import os
import random
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from hfo_bridge.link import check_not_bootstrapping

TEAMMATES = {"base": "base_left", "helios": "HELIOS_left"}
PORTS_PER_SERVER = 3  # the agent/player port P, the trainer's coach port P+1, olcoach P+2
READY_LINE = "Waiting for player-controlled agent"
PORT_RANGE = (20000, 60000)


class HFOError(RuntimeError):
    """HFO is missing, misconfigured, or the server failed."""


def check_root(hfo_root):
    """The resolved HFO install directory; HFOError naming what is missing otherwise."""
    if hfo_root is None or str(hfo_root) == "":
        raise HFOError("no HFO install given: pass --hfo-root PATH or set HFO_ROOT")
    root = Path(hfo_root).expanduser().resolve()
    if not root.is_dir():
        raise HFOError(f"--hfo-root {str(hfo_root)!r} is not a directory")
    needed = {
        "bin/HFO": "the HFO launcher script",
        "bin/rcssserver": "the rcssserver binary",
        "hfo/hfo.py": "the `hfo` python module",
        "hfo/libhfo_c.so": "the `hfo` module's C library (libhfo_c.so)",
        "bin/teams/base/config/formations-dt": "the base team's formations",
    }
    missing = [f"{rel} ({what})" for rel, what in needed.items() if not (root / rel).exists()]
    if missing:
        raise HFOError(
            f"--hfo-root {str(root)!r} is not a built HFO install; missing: {'; '.join(missing)}"
        )
    return root


def check_teammate(teammate, root=None):
    """HFOError unless `teammate` is one HFO ships offline (and, given `root`, is installed)."""
    if teammate not in TEAMMATES:
        raise HFOError(f"unknown teammate {teammate!r}; valid: {', '.join(sorted(TEAMMATES))}")
    if root is not None and not (Path(root) / "bin" / "teams" / teammate).is_dir():
        raise HFOError(f"teammate {teammate!r} is not installed under {root}/bin/teams")


def load_hfo_module(root):
    """Import the `hfo` python package of the install at `root` (not whatever is on sys.path)."""
    package = Path(root) / "hfo"
    spec = importlib.util.spec_from_file_location(
        "hfo", package / "__init__.py", submodule_search_locations=[str(package)]
    )
    module = importlib.util.module_from_spec(spec)
    previous = sys.modules.get("hfo")
    sys.modules["hfo"] = module
    try:
        spec.loader.exec_module(module)
    except OSError as error:
        if previous is None:
            del sys.modules["hfo"]
        raise HFOError(f"cannot load {package}/libhfo_c.so: {error}") from error
    return module


def connect_client(server):
    """HFO's own client (`hfo.HFOEnvironment`) in this process, connected to the started
    `server` as the agent, with the high-level feature set. With the server's game logs on,
    the client writes its own log beside them (`game_log.read_agent_commands`)."""
    hfo = load_hfo_module(server.root)
    env = hfo.HFOEnvironment()
    env.connectToServer(
        hfo.HIGH_LEVEL_FEATURE_SET,
        server.config_dir,
        server.port,
        "localhost",
        server.team_name,
        False,
        str(server.game_log_dir) if server.game_log_dir else "",
    )
    return env


def port_free(port):
    """True when UDP `port` on localhost can be bound (rcssserver's sockets are UDP)."""
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sock:
        try:
            sock.bind(("", port))
        except OSError:
            return False
    return True


def check_ports(port):
    """HFOError unless the server's ports P, P+1, P+2 are valid and free."""
    if not 1024 <= port <= 65535 - PORTS_PER_SERVER:
        raise HFOError(f"--port {port} is out of range; valid: 1024..{65535 - PORTS_PER_SERVER}")
    busy = [p for p in range(port, port + PORTS_PER_SERVER) if not port_free(p)]
    if busy:
        raise HFOError(
            f"port(s) {busy} busy: a server at --port {port} needs {port}..{port + 2} free"
        )


def find_free_port(avoid=(), rng=None):
    """A base port P with P, P+1, P+2 free (randomised so concurrent runs rarely collide)."""
    rng = rng or random.Random()
    for _ in range(200):
        port = rng.randrange(*PORT_RANGE)
        span = set(range(port, port + PORTS_PER_SERVER))
        if span.isdisjoint(avoid) and all(port_free(p) for p in span):
            return port
    raise HFOError(f"no three consecutive free UDP ports found in {PORT_RANGE}")


class Server:
    """One `bin/HFO` process group: `start()` returns once the agent may connect."""

    def __init__(
        self,
        hfo_root,
        teammate="base",
        *,
        port=None,
        seed=-1,
        trials=-1,
        frames_per_trial=1000,
        untouched_time=100,
        log_dir=".",
        start_timeout=60.0,
        note=False,
        game_logs=None,
    ):
        self.root = check_root(hfo_root)
        check_teammate(teammate, self.root)
        if port is not None:
            check_ports(port)
        self.teammate = teammate
        self.port = port
        self.seed, self.trials = seed, trials
        self.frames_per_trial, self.untouched_time = frames_per_trial, untouched_time
        self.log_dir = Path(log_dir)
        self.start_timeout = start_timeout
        self.note = note
        self.game_logs = Path(game_logs) if game_logs else None
        self.game_log_dir = None  # this start's folder under game_logs
        self.process = None
        self.workdir = None
        self.log_path = None
        self.log_offset = 0

    @property
    def team_name(self):
        """The agent's team: HFO names it after the offense team."""
        return TEAMMATES[self.teammate]

    @property
    def config_dir(self):
        """The base team's formations, which HFO's agent client reads."""
        return str(self.root / "bin" / "teams" / "base" / "config" / "formations-dt")

    def command(self, game_log_dir=None):
        """The `bin/HFO` command line for the paper's 2v2 setting; with `game_log_dir`,
        rcssserver writes its game (.rcg) and command (.rcl) logs there."""
        logging = [f"--log-dir={game_log_dir}"] if game_log_dir else ["--no-logging"]
        return [
            sys.executable,
            str(self.root / "bin" / "HFO"),
            "--headless",
            "--fullstate",
            *logging,
            "--offense-agents=1",
            "--offense-npcs=1",
            "--defense-npcs=2",
            f"--offense-team={self.teammate}",
            "--defense-team=base",
            f"--port={self.port}",
            f"--seed={self.seed}",
            f"--trials={self.trials}",
            f"--frames-per-trial={self.frames_per_trial}",
            f"--untouched-time={self.untouched_time}",
        ]

    def start(self):
        """Launch the server and wait until it waits for the agent; HFOError on failure."""
        check_not_bootstrapping()
        if self.process is not None:
            raise HFOError("server already started")
        if self.port is None:
            self.port = find_free_port()
        self.log_dir.mkdir(parents=True, exist_ok=True)
        if self.game_logs:  # a folder a start: rcssserver names its logs by the second
            self.game_logs.mkdir(parents=True, exist_ok=True)
            self.game_log_dir = Path(
                tempfile.mkdtemp(prefix=f"port{self.port}-", dir=self.game_logs)
            )
        self.workdir = tempfile.mkdtemp(prefix=f"hfo-{self.port}-")
        self.log_path = self.log_dir / f"hfo-server-{self.port}.log"
        env = dict(os.environ, HOME=self.workdir, PYTHONUNBUFFERED="1")
        with open(self.log_path, "ab") as log:
            self.log_offset = log.tell()  # a reused port appends: read only this start's lines
            self.process = subprocess.Popen(
                self.command(self.game_log_dir),
                cwd=self.workdir,
                env=env,
                stdout=log,
                stderr=subprocess.STDOUT,
                stdin=subprocess.DEVNULL,
                start_new_session=True,
            )
        if self.note:
            note = {"pgid": self.process.pid, "workdir": self.workdir}
            self.note_path.write_text(json.dumps(note))
        try:
            self._wait_ready()
        except BaseException:
            self.stop()
            raise
        return self

    @property
    def note_path(self):
        """Where a noted server leaves its group and folder for `reap` until it is stopped."""
        return self.log_dir / f"server-{self.port}.json"

    def _wait_ready(self):
        deadline = time.monotonic() + self.start_timeout
        while time.monotonic() < deadline:
            with open(self.log_path, "rb") as log:
                log.seek(self.log_offset)
                output = log.read().decode(errors="replace")
            if READY_LINE in output:
                return
            if self.process.poll() is not None:
                raise HFOError(
                    f"bin/HFO exited with code {self.process.returncode} before accepting the "
                    f"agent; its output ({self.log_path}):\n{self.log_tail()}"
                )
            time.sleep(0.05)
        raise HFOError(
            f"bin/HFO did not wait for the agent within {self.start_timeout:.0f} s; its output "
            f"({self.log_path}):\n{self.log_tail()}"
        )

    def log_tail(self, lines=20):
        """The last `lines` lines of the server's output (for error messages)."""
        if self.log_path is None or not self.log_path.exists():
            return ""
        return "\n".join(self.log_path.read_text(errors="replace").splitlines()[-lines:])

    def stop(self, grace=2.0):
        """End the whole process group (TERM, then KILL) and remove the temporary directory."""
        if self.process is not None:
            with contextlib.suppress(ProcessLookupError):
                os.killpg(self.process.pid, signal.SIGTERM)
            with contextlib.suppress(subprocess.TimeoutExpired):
                self.process.wait(timeout=grace)
            # NPCs and rcssserver share the group; any straggler gets KILL, and we wait
            # until the group is gone (orphans are reaped by init, not by us).
            with contextlib.suppress(ProcessLookupError):
                os.killpg(self.process.pid, signal.SIGKILL)
            with contextlib.suppress(subprocess.TimeoutExpired):
                self.process.wait(timeout=grace)
            deadline = time.monotonic() + 10 * grace
            while group_alive(self.process.pid) and time.monotonic() < deadline:
                time.sleep(0.05)
            self.process = None
        if self.workdir is not None:
            shutil.rmtree(self.workdir, ignore_errors=True)
            self.workdir = None
        if self.note:
            self.note_path.unlink(missing_ok=True)

    def __enter__(self):
        return self.start()

    def __exit__(self, *exc):
        self.stop()


def exit_on_sigterm():
    """Turn SIGTERM into SystemExit so every `finally` stops its servers."""
    signal.signal(signal.SIGTERM, lambda *_: sys.exit(128 + signal.SIGTERM))


def reap(log_dir, port):
    """End a noted server on `port` whose owner died without stopping it (its process group
    and folder); nothing if it was stopped (its note is gone)."""
    note_path = Path(log_dir) / f"server-{port}.json"
    if not note_path.exists():
        return
    note = json.loads(note_path.read_text())
    if Path(note["workdir"]).exists():  # not stopped: the group is still that server's
        with contextlib.suppress(ProcessLookupError, PermissionError):
            os.killpg(note["pgid"], signal.SIGKILL)
        shutil.rmtree(note["workdir"], ignore_errors=True)
    note_path.unlink()


def reap_all(log_dir):
    """`reap` every noted server in `log_dir` (after a worker was killed, ports unknown)."""
    for note_path in Path(log_dir).glob("server-*.json"):
        reap(log_dir, int(note_path.stem.removeprefix("server-")))


def group_alive(pgid):
    """True while any process of group `pgid` exists (for leak checks)."""
    try:
        os.killpg(pgid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True
