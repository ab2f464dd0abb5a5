"""Bad input is refused with a clear error before any server starts (no HFO needed)."""

import socket

import jax
import pytest
from hfo_fakes import partial_root

from hfo_bridge import launcher, validate
from otlpp_jax import cli, dqn, library, team_model


def test_missing_root_says_how_to_give_one():
    with pytest.raises(launcher.HFOError, match="--hfo-root PATH or set HFO_ROOT"):
        launcher.check_root(None)


def test_root_that_is_not_a_directory(tmp_path):
    with pytest.raises(launcher.HFOError, match="is not a directory"):
        launcher.check_root(tmp_path / "nowhere")


def test_root_without_hfo_names_every_missing_piece(tmp_path):
    with pytest.raises(launcher.HFOError) as error:
        launcher.check_root(partial_root(tmp_path))
    for piece in ("bin/HFO", "the `hfo` python module", "libhfo_c.so"):
        assert piece in str(error.value)


def test_root_names_only_what_is_missing(tmp_path):
    root = partial_root(tmp_path, "bin/HFO", "bin/rcssserver", "hfo/hfo.py")
    with pytest.raises(launcher.HFOError) as error:
        launcher.check_root(root)
    message = str(error.value)
    assert "libhfo_c.so" in message and "bin/HFO (" not in message and "hfo/hfo.py" not in message


def test_unloadable_library_is_named(tmp_path):
    root = partial_root(tmp_path, "hfo/__init__.py", "hfo/libhfo_c.so")
    with pytest.raises(launcher.HFOError, match="cannot load .*libhfo_c.so"):
        launcher.load_hfo_module(root)


def test_unknown_teammate_lists_the_valid_ones():
    with pytest.raises(launcher.HFOError, match="unknown teammate 'agent2d'; valid: base, helios"):
        launcher.check_teammate("agent2d")


def test_busy_port_is_refused():
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sock:
        sock.bind(("", 0))
        busy = sock.getsockname()[1]
        with pytest.raises(launcher.HFOError, match=f"busy: a server at --port {busy - 1}"):
            launcher.check_ports(busy - 1)
    with pytest.raises(launcher.HFOError, match="out of range"):
        launcher.check_ports(80)


def test_free_port_spans_avoid_each_other():
    first = launcher.find_free_port()
    second = launcher.find_free_port(avoid=range(first, first + launcher.PORTS_PER_SERVER))
    assert abs(first - second) >= launcher.PORTS_PER_SERVER
    assert all(launcher.port_free(p) for p in range(second, second + 3))


def test_library_of_other_dimensions_is_refused(tmp_path):
    config = dqn.DQNConfig(hidden_sizes=(8,), num_features=10, learning_starts=1, buffer_size=4)
    params = dqn.init_params(jax.random.key(0), config)
    states = jax.numpy.zeros((4, 10))
    lib = library.make([params], [team_model.fit(states, states)], ["other"])
    library.save(tmp_path / "lib", lib, config)
    with pytest.raises(validate.RunError, match="10 features and 11 actions; HFO's task has 12"):
        validate.load_library(tmp_path / "lib")


def test_cli_reports_missing_hfo_before_starting(tmp_path, capsys):
    root = partial_root(tmp_path, "bin/HFO")
    argv = ["validate", "--hfo-root", str(root), "--library", str(tmp_path), "--out", "x"]
    with pytest.raises(SystemExit, match="otlpp validate: .*libhfo_c.so"):
        cli.main(argv)
    assert not (tmp_path / "x").exists()
