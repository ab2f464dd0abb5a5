"""The agent's connection to a server: `hfo.HFOEnvironment` here or in a child process.

HFO's C client cannot reconnect within one process after its server died (librcsc keeps the
team strategy global) and calls `exit(1)` when the server is gone while connecting. So either
the client lives in a child process (`ProcessLink`: a dead server costs a child, and a learner
in the parent keeps its state, at one process hop per cycle), or in this process (`LocalLink`:
no hop, and the process must end after a server death; validation workers do that). `LocalLink`
also drives any object with HFOEnvironment's API (tests' fakes). Both
answer `run(command, params, cycles) -> (status, cycles run, features)`: up to `cycles`
server cycles of one HFO action, stopping at a trial's end. This module imports no JAX, so
a child starts fast.
"""

import contextlib
import multiprocessing
import os

import numpy as np

IN_GAME = 0
SERVER_DOWN = 5
QUIT = 14


class LinkDown(RuntimeError):
    """The server or the child process holding the agent is gone."""


class ChildStartError(RuntimeError):
    """A child process died while it started, before any of the bridge ran in it: not a
    server fault, so nothing is retried."""


def start_failure(code=None):
    """The ChildStartError of a child that exited with `code` (None: is exiting) before it
    started."""
    how = "is failing" if code is None else f"exited (code {code})"
    return ChildStartError(
        f"a child process of the HFO bridge {how} while it started, before it "
        "ran any of the bridge: with multiprocessing's spawn each child imports the main "
        "module again, and it failed there (its error is printed above). A script that calls "
        'hfo_bridge must keep that code under `if __name__ == "__main__":`; no server was '
        "at fault"
    )


def check_not_bootstrapping():
    """ChildStartError when called while a spawned child imports the main module (the script
    has no `__main__` guard): stop before a server starts in the child."""
    if getattr(multiprocessing.current_process(), "_inheriting", False):
        raise start_failure()


class LocalLink:
    """An HFOEnvironment-like object in this process."""

    def __init__(self, hfo_env):
        self.hfo = hfo_env

    @classmethod
    def connect(cls, server):
        """Connect HFO's client in this process to a started `launcher.Server`."""
        from hfo_bridge import launcher

        return cls(launcher.connect_client(server))

    def features(self):
        return np.array(self.hfo.getState(), dtype=np.float32)

    def run(self, command, params, cycles):
        status, done = IN_GAME, 0
        while done < cycles and status == IN_GAME:
            self.hfo.act(command, *params)
            status = int(self.hfo.step())
            done += 1
            if status == SERVER_DOWN:
                raise LinkDown("the HFO server is down (SERVER_DOWN)")
        return status, done, self.features()

    def close(self):
        self.hfo.act(QUIT)
        self.hfo.step()


def redirect_output(log_path):
    """Send this process's stdout and stderr (HFO's C client chatter) to `log_path`."""
    log = os.open(log_path, os.O_WRONLY | os.O_CREAT | os.O_APPEND, 0o644)
    os.dup2(log, 1)
    os.dup2(log, 2)


def _serve(conn, server, log_path):
    """Child process: say it started, connect an agent, then answer `run` requests until
    told to quit."""
    conn.send(("started", None))
    redirect_output(log_path)
    link = LocalLink.connect(server)
    conn.send(("ready", link.features()))
    while True:
        request = conn.recv()
        if request is None:
            return
        try:
            conn.send(("ok", link.run(*request)))
        except LinkDown as error:
            conn.send(("down", str(error)))
            return


class _Address:
    """What a child needs of a `launcher.Server` to connect (picklable)."""

    def __init__(self, server):
        self.root, self.config_dir = server.root, server.config_dir
        self.port, self.team_name = server.port, server.team_name
        self.game_log_dir = server.game_log_dir


class ProcessLink:
    """An agent connected to `server` (a started `launcher.Server`) from a child process."""

    def __init__(self, server, timeout=60.0):
        self.timeout = timeout
        context = multiprocessing.get_context("spawn")
        self.conn, child = context.Pipe()
        self.process = context.Process(
            target=_serve,
            args=(child, _Address(server), str(server.log_dir / f"hfo-agent-{server.port}.log")),
            daemon=True,
        )
        self.process.start()
        child.close()
        self._receive(starting=True)
        _, self.initial = self._receive()

    def _receive(self, starting=False):
        if not self.conn.poll(self.timeout):
            raise LinkDown(f"no answer from the HFO agent within {self.timeout:.0f} s")
        try:
            kind, payload = self.conn.recv()
        except (EOFError, OSError) as error:
            if starting:
                self.process.join(timeout=5)
                raise start_failure(self.process.exitcode) from error
            raise LinkDown(f"the HFO agent process died ({error!r})") from error
        if kind == "down":
            raise LinkDown(payload)
        return kind, payload

    def features(self):
        return self.initial

    def run(self, command, params, cycles):
        try:
            self.conn.send((command, tuple(params), cycles))
        except (BrokenPipeError, OSError) as error:
            raise LinkDown(f"the HFO agent process is gone ({error!r})") from error
        return self._receive()[1]

    def close(self):
        """Stop the child (politely if it still answers)."""
        if self.process.is_alive():
            with contextlib.suppress(BrokenPipeError, OSError):
                self.conn.send(None)
            self.process.join(timeout=2)
        if self.process.is_alive():
            self.process.kill()
            self.process.join(timeout=2)
        self.conn.close()
