"""The agent's connection to a server: `hfo.HFOEnvironment` here or in a child process.

HFO's C client cannot reconnect within one process after its server died (librcsc keeps the
team strategy global) and calls `exit(1)` when the server is gone while connecting, so the
bridge keeps it in a child process (`ProcessLink`): a dead server costs a child, not the run.
`LocalLink` drives any object with HFOEnvironment's API in-process (tests' fakes). Both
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


class LocalLink:
    """An HFOEnvironment-like object in this process."""

    def __init__(self, hfo_env):
        self.hfo = hfo_env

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


def _serve(conn, hfo_root, config_dir, port, team_name, log_path):
    """Child process: connect an agent, then answer `run` requests until told to quit.
    The C client's chatter (stdout, stderr) goes to `log_path`."""
    from hfo_bridge import launcher

    log = os.open(log_path, os.O_WRONLY | os.O_CREAT | os.O_APPEND, 0o644)
    os.dup2(log, 1)
    os.dup2(log, 2)

    hfo = launcher.load_hfo_module(hfo_root)
    env = hfo.HFOEnvironment()
    env.connectToServer(hfo.HIGH_LEVEL_FEATURE_SET, config_dir, port, "localhost", team_name, False)
    link = LocalLink(env)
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


class ProcessLink:
    """An agent connected to `server` (a started `launcher.Server`) from a child process."""

    def __init__(self, server, timeout=60.0):
        self.timeout = timeout
        context = multiprocessing.get_context("spawn")
        self.conn, child = context.Pipe()
        self.process = context.Process(
            target=_serve,
            args=(
                child,
                str(server.root),
                server.config_dir,
                server.port,
                server.team_name,
                str(server.log_dir / f"hfo-agent-{server.port}.log"),
            ),
            daemon=True,
        )
        self.process.start()
        child.close()
        _, self.initial = self._receive()

    def _receive(self):
        if not self.conn.poll(self.timeout):
            raise LinkDown(f"no answer from the HFO agent within {self.timeout:.0f} s")
        try:
            kind, payload = self.conn.recv()
        except (EOFError, OSError) as error:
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
