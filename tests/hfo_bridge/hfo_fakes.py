"""A fake HFOEnvironment and server, for the faults CI cannot stage with a real server (it
dies mid-episode). A module of its own: `conftest` names clash across test directories."""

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
