"""The reference controller program (``cpp/reference_controller``): where it is, how to run it.

The program is C with no rtdsst code; CMake builds it beside the kernel and installs
it into the package as ``rtdsst/bin/reference_controller``. :func:`reference_controller_path`
finds it; :class:`ReferenceController` runs it for a test or a demonstration (its
arguments from a test description: :func:`controller_arguments`).
"""

from __future__ import annotations

import os
import select
import signal
import subprocess
import time
from pathlib import Path

#: Environment variable that names the program explicitly (a lab's own build, a CI artefact).
ENV_PATH = "RTDSST_REFERENCE_CONTROLLER"
PROGRAM = "reference_controller"


def _candidates() -> list[Path]:
    import rtdsst

    package = Path(rtdsst.__file__).resolve().parent
    found = [package / "bin" / PROGRAM]  # a wheel (pip install .)
    # an editable install: scikit-build-core keeps its build tree in <checkout>/build/<wheel tag>
    checkout = package.parents[1]
    if (checkout / "cpp" / "reference_controller").is_dir():
        found += sorted((checkout / "build").glob(f"*/cpp/reference_controller/{PROGRAM}"))
        found.append(checkout / "build" / "reference-controller" / PROGRAM)
    return found


def reference_controller_path() -> Path:
    """The reference controller's executable.

    Looked for in this order: ``$RTDSST_REFERENCE_CONTROLLER``; the copy installed with
    the package (``rtdsst/bin``); in a checkout, the editable install's build tree
    (``build/*/cpp/reference_controller``) and ``build/reference-controller``
    (:func:`build_reference_controller`).

    Raises
    ------
    FileNotFoundError
        None of them exists (the message says how to build it).
    """
    given = os.environ.get(ENV_PATH)
    if given:
        path = Path(given)
        if not (path.is_file() and os.access(path, os.X_OK)):
            raise FileNotFoundError(f"${ENV_PATH} = {given}: not an executable file")
        return path
    for path in _candidates():
        if path.is_file() and os.access(path, os.X_OK):
            return path
    raise FileNotFoundError("the reference controller is not built: run `make install` in the checkout, or "
                            "`cmake -S cpp/reference_controller -B build/reference-controller && cmake --build "
                            f"build/reference-controller`, or set ${ENV_PATH}")


def build_reference_controller(checkout: Path | None = None) -> Path:
    """Build the program with CMake into ``<checkout>/build/reference-controller``; return its path.

    For a checkout whose package was installed without it (``RTDSST_BUILD_CONTROLLER=OFF``).
    """
    import shutil
    import sys

    import rtdsst

    checkout = Path(rtdsst.__file__).resolve().parents[2] if checkout is None else Path(checkout)
    source = checkout / "cpp" / "reference_controller"
    build = checkout / "build" / "reference-controller"
    cmake = shutil.which("cmake", path=str(Path(sys.executable).parent)) or shutil.which("cmake")
    if cmake is None:
        raise FileNotFoundError("cmake not found: install it (pip install cmake) to build the reference controller")
    for cmd in ([cmake, "-S", str(source), "-B", str(build), "-DCMAKE_BUILD_TYPE=Release"],
                [cmake, "--build", str(build)]):
        subprocess.run(cmd, check=True, stdout=subprocess.DEVNULL)
    return build / PROGRAM


def _numbers(values) -> str:
    return ",".join(repr(float(v)) for v in values)


def target_placement(realtime) -> list[str]:
    """``--cpu`` and ``--priority`` that make the reference controller answer as a target of its own does.

    A lab's controller runs on its own machine: rtdsst's load never delays it. On the
    host of the loop the nearest to that is SCHED_FIFO one above every loop process
    (:func:`rtdsst.rt.settings.top_priority`: the soil's, the top of the chain, + 1)
    on the loop's critical core (:func:`rtdsst.rt.settings.critical_core`; any core
    when ``realtime.pin`` is off): a command wakes it at once, ahead of the link node
    that sent it and of any other process there, and its ticks are on time. Its work
    is a few microseconds a sample, so the loop on that core loses nothing to it.
    Where FIFO is not permitted the program warns and runs at the normal policy.
    """
    from rtdsst.rt.settings import critical_core, top_priority

    core = critical_core(realtime)
    return ["--cpu", str(-1 if core is None else core), "--priority", str(top_priority(realtime))]


def specimen_arguments(structure) -> list[str]:
    """The reference controller's specimen options for ``structure`` (a StructureSpec).

    The chain of springs and dashpots as such (``--stiffness``, ``--damping``); any other
    specimen (a tree, damping ratios, matrices from files) as its lumped masses and its
    K and C matrices, row by row.
    """
    if structure.source == "shear" and not structure.attached_to and not structure.damping_ratios:
        return ["--mass", _numbers(structure.masses), "--stiffness", _numbers(structure.stiffnesses),
                "--damping", _numbers(structure.dampings)]
    from rtdsst.models.es import ESModel

    es = ESModel.from_spec(structure)
    return ["--mass", _numbers(es.masses), "--stiffness-matrix", _numbers(es.K.ravel()),
            "--damping-matrix", _numbers(es.C.ravel())]


def controller_arguments(config, clock: str | None = None, placed: bool = True) -> list[str]:
    """Arguments that make the reference controller the table and specimen of ``config``.

    The nominal G(s) (``[table]``), the ES (``[structure]``), the rate (``loop.rate``),
    the table's limits (``[limits]``), the datagram layouts and the clock of
    ``[table.link]`` (``clock`` overrides it); with ``placed``, its placement as a
    target of its own (:func:`target_placement` of ``[realtime]``).
    """
    from rtdsst.link.codec import DatagramLayout

    link = config.table.link
    s, lim = config.structure, config.limits
    placement = target_placement(config.realtime) if placed else []
    return placement + ["--rate", repr(float(config.loop.rate)), "--clock", clock or link.clock,
            "--table-num", _numbers(config.table.numerator), "--table-den", _numbers(config.table.denominator),
            *specimen_arguments(s),
            "--accel-limit", repr(float(lim.acceleration)), "--stroke", repr(float(lim.stroke)),
            "--velocity-limit", repr(float(lim.velocity)),
            "--command-layout", DatagramLayout(link.command).controller_spec(),
            "--sensor-layout", DatagramLayout(link.sensors).controller_spec()]


class ReferenceController:
    """The reference controller as a child process on a loopback port (a context manager).

    Parameters
    ----------
    args : sequence of str
        Its arguments (see ``reference_controller --help``, :func:`controller_arguments`);
        ``--port 0`` is added unless a port is given: the port it chose is :attr:`port`.
    max_seconds : float
        It exits by itself after this time, whatever happens to the caller.
    binary : Path, optional
        Default :func:`reference_controller_path`.

    Attributes
    ----------
    port : int
        Its UDP port (127.0.0.1).
    summary : dict
        Its counters after :meth:`stop` (``steps``, ``commands``, ``watchdog_ramps``, ...).
    output : list of str
        Every line it printed (events with ``--verbose``).
    """

    def __init__(self, args=(), max_seconds: float = 60.0, binary: Path | None = None) -> None:
        self.args = list(args)
        if "--port" not in self.args:
            self.args += ["--port", "0"]
        self.args += ["--max-seconds", repr(float(max_seconds))]
        self.binary = Path(binary) if binary is not None else reference_controller_path()
        self.process: subprocess.Popen | None = None
        self.port = 0
        self.summary: dict = {}
        self.output: list[str] = []
        self.stderr = ""

    def start(self, timeout: float = 10.0) -> ReferenceController:
        self.process = subprocess.Popen([str(self.binary), *self.args], stdout=subprocess.PIPE,
                                        stderr=subprocess.PIPE, text=True)
        line = self._readline(timeout)
        if not line.startswith("ready "):
            self.stop()
            raise RuntimeError(f"reference controller did not start: {line.strip() or self.stderr.strip()}")
        self.port = int(line.split()[1].rsplit(":", 1)[1])
        return self

    def _readline(self, timeout: float) -> str:
        end = time.monotonic() + timeout
        out = self.process.stdout
        while time.monotonic() < end:
            ready, _, _ = select.select([out], [], [], max(0.0, end - time.monotonic()))
            if ready:
                line = out.readline()
                self.output.append(line.rstrip("\n"))
                return line
        return ""

    def stop(self, timeout: float = 10.0) -> dict:
        """Ask it to end (SIGTERM), wait, and parse its summary line."""
        p = self.process
        if p is None:
            return self.summary
        if p.poll() is None:
            p.send_signal(signal.SIGTERM)
        try:
            rest, err = p.communicate(timeout=timeout)
        except subprocess.TimeoutExpired:
            p.kill()
            rest, err = p.communicate()
        self.output += rest.splitlines()
        self.stderr = err
        for line in self.output:
            if line.startswith("summary "):
                self.summary = {k: float(v) for k, v in (item.split("=", 1) for item in line.split()[1:])}
        self.process = None
        return self.summary

    def __enter__(self) -> ReferenceController:
        return self.start()

    def __exit__(self, *exc) -> None:
        self.stop()
