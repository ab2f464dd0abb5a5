"""Sessions: `nox -s test`, `nox -s lint`, `nox -s bench`, `nox -s demo`, `nox -s docs`."""

import nox

nox.options.sessions = ["test", "lint"]
nox.options.reuse_existing_virtualenvs = True


@nox.session
def test(session: nox.Session) -> None:
    """The test suite: small configs, on two pytest-xdist workers a file at a time (XLA's
    compiles are single-threaded, so two workers keep both cores busy: 751 s on 2 cores
    against 963 s in one process, 2026-12-18); module fixtures stay with their file. The 25
    slowest tests are listed at the end, so every CI log says where the time goes."""
    session.install("-e", ".[test]")
    session.run(
        "pytest",
        *(session.posargs or ["-q", "-n", "2", "--dist", "loadfile", "--durations=25"]),
        env={"JAX_PLATFORMS": "cpu"},
    )


@nox.session
def lint(session: nox.Session) -> None:
    """ruff check and format check."""
    session.install("ruff>=0.6")
    session.run("ruff", "check", ".")
    session.run("ruff", "format", "--check", ".")


@nox.session
def bench(session: nox.Session) -> None:
    """Every Performance figure of DESIGN.md, each as a ratio to a same-run baseline."""
    session.install("-e", ".")
    session.run(
        "python", "-m", "otlpp_jax.experiments.bench", *(session.posargs or ["--out", "bench.json"])
    )


@nox.session
def demo(session: nox.Session) -> None:
    """The paper's protocol at the demo preset into runs/demo/ (under 10 minutes on 2 cores);
    a previous demo run there is replaced."""
    session.install("-e", ".")
    session.run(
        "otlpp", "reproduce", "--preset", "demo", "--out", "runs/demo", "--force", *session.posargs
    )


@nox.session
def docs(session: nox.Session) -> None:
    """The API reference of the three packages, from their docstrings (pdoc), into
    build/api/; any warning fails the build."""
    session.install("-e", ".", "pdoc>=14")
    session.run(
        "python",
        "-W",
        "error",
        "-m",
        "pdoc",
        "otlpp_jax",
        "surrogate",
        "hfo_bridge",
        "--docformat",
        "markdown",
        "-o",
        "build/api",
        *session.posargs,
    )
