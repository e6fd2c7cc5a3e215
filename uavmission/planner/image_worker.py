"""The plan's PNGs drawn by a second process while the first one plans.

Importing matplotlib and drawing ``map.png`` and ``convergence.png`` is most
of what ``uavmission plan`` does besides planning (about 0.45 s of imports and
0.45 s of drawing).  :class:`ImageWorker` starts a child interpreter when the
command starts; it imports matplotlib and :mod:`.plots` (and draws a small
figure, which loads the fonts) while this process loads the scenario and
plans.  The plan is then sent to it as plain data (:func:`plot_view`: what the
figures read of a :class:`~.run.Plan`, numpy arrays, numbers and strings) and
the PNGs come back as bytes, drawn by the same functions as in this process:
the same files.  The child is started only when a CPU is free for it (at least
two, and at most one less than their number running or waiting at that moment;
where that cannot be read, the load average): on a busy machine it would only
compete with this process.  Without it, or if it fails
in any way, the images are drawn here.  ``UAVMISSION_IMAGE_WORKER=0`` turns
the child off, ``=1`` starts it whatever the load.
"""

from __future__ import annotations

import io
import logging
import os
import pickle
import subprocess
import sys
import threading
from pathlib import Path
from types import SimpleNamespace
from typing import TYPE_CHECKING

from .._system import usable_cpus

if TYPE_CHECKING:  # pragma: no cover
    from .run import Plan

log = logging.getLogger(__name__)

_PKG_ROOT = Path(__file__).resolve().parent.parent.parent
_TIMEOUT_S = 300.0


def plots_geo(plan: "Plan") -> tuple:
    """The map's lat/lon axes (:func:`.plots.geo_ticks`), computed here: the child has no frame."""
    from .mapview import geo_ticks, view

    return geo_ticks(plan, view(plan))


def plot_view(plan: "Plan") -> SimpleNamespace:
    """What :func:`.plots.plot_map` and :func:`.plots.plot_convergence` read of
    ``plan``, as picklable plain data with the same attribute names."""
    sc, t, p, r = plan.scenario, plan.terrain, plan.paths, plan.result
    ns = SimpleNamespace
    ref = plan.refinement
    return ns(
        scenario=ns(name=sc.name, target_m=sc.target_m, terminal_radius_m=float(sc.terminal_radius_m), alt_m=sc.alt_m,
                    doc=ns(uav=[ns(name=u.name) for u in sc.doc.uav],
                           flight=ns(margin_m=sc.doc.flight.margin_m,
                                     vertical_clearance_m=sc.doc.flight.vertical_clearance_m))),
        terrain=ns(extent_m=t.extent_m, elevation_m=t.elevation_m, cell_m=t.cell_m, shape=t.shape,
                   east0_m=t.east0_m, north0_m=t.north0_m, peak_m=t.peak_m),
        problem=ns(masks=plan.problem.masks),
        paths=ns(waypoints_m=p.waypoints_m, arrival_s=p.arrival_s, length_m=p.length_m),
        approach_deg=plan.approach_deg, feasible=plan.feasible, arrival_spread_pct=plan.arrival_spread_pct,
        geo=plots_geo(plan), cost=plan.cost, seed=plan.seed, attempts=plan.attempts,
        generations_total=plan.generations_total,
        evaluations_total=plan.evaluations_total,
        refinement=None if ref is None else ns(applied=bool(getattr(ref, "applied", False))),
        result=ns(nit=r.nit, nfev=r.nfev, best_history=r.best_history, worst_history=r.worst_history,
                  first_feasible_generation=r.first_feasible_generation),
    )


def convergence_title(plan: "Plan") -> str:
    return f"{plan.scenario.name}: convergence (seed {plan.seed})"


def render(view: SimpleNamespace, title: str, names: tuple[str, ...] = ("map.png", "convergence.png", "profile.png")
           ) -> dict[str, bytes]:
    """``{"map.png": ..., "convergence.png": ..., "profile.png": ...}`` of a :func:`plot_view`
    (those of ``names``)."""
    from . import plots

    draws = {"map.png": lambda buf: plots.plot_map(view, buf),
             "convergence.png": lambda buf: plots.plot_convergence(view.result, buf, title=title),
             "profile.png": lambda buf: plots.plot_profile(view, buf)}
    out = {}
    for name in names:
        buf = io.BytesIO()
        draws[name](buf)
        out[name] = buf.getvalue()
    return out


def _render_two_ways(view: SimpleNamespace, title: str) -> dict[str, bytes]:
    """:func:`render`, the map drawn by a fork of this process while this one draws the other
    two (the planning process only waits by then: the two CPUs draw); sequentially where there
    is no fork, or if the fork fails."""
    if not hasattr(os, "fork"):
        return render(view, title)
    r, w = os.pipe()
    try:
        pid = os.fork()
    except OSError:
        os.close(r)
        os.close(w)
        return render(view, title)
    if pid == 0:  # pragma: no cover  (the fork: draw the map, hand it over, leave at once)
        os.close(r)
        code = 1
        try:
            with os.fdopen(w, "wb") as f:
                f.write(pickle.dumps(render(view, title, ("map.png",)), protocol=pickle.HIGHEST_PROTOCOL))
            code = 0
        finally:
            os._exit(code)
    os.close(w)
    out = render(view, title, ("convergence.png", "profile.png"))
    with os.fdopen(r, "rb") as f:
        data = f.read()
    _, status = os.waitpid(pid, 0)
    try:
        out.update(pickle.loads(data) if status == 0 else render(view, title, ("map.png",)))
    except (pickle.UnpicklingError, EOFError):
        out.update(render(view, title, ("map.png",)))
    return {name: out[name] for name in ("map.png", "convergence.png", "profile.png")}


class ImageWorker:
    """The child process; :meth:`submit` the plan, then :meth:`png` each file."""

    def __init__(self, proc: subprocess.Popen | None):
        self._proc = proc
        self._pngs: dict[str, bytes] | None = None
        self._sender: threading.Thread | None = None

    @classmethod
    def start(cls) -> "ImageWorker":
        """Start the child if a CPU is free for it (see the module's docstring)."""
        if not _cpu_free(os.environ.get("UAVMISSION_IMAGE_WORKER", "").strip()):
            return cls(None)
        env = dict(os.environ)
        paths = [str(_PKG_ROOT)] + [p for p in env.get("PYTHONPATH", "").split(os.pathsep) if p]
        env["PYTHONPATH"] = os.pathsep.join(paths)
        try:
            proc = subprocess.Popen([sys.executable, "-c", f"from {__name__} import serve; serve()"], env=env,
                                    stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.DEVNULL)
        except OSError as exc:
            log.debug("no image worker: %s", exc)
            return cls(None)
        return cls(proc)

    def submit(self, plan: "Plan") -> None:
        """Send the plan to the child (from a thread: the child may still be importing)."""
        self._plan = plan
        if self._proc is None:
            return
        payload = pickle.dumps((plot_view(plan), convergence_title(plan)), protocol=pickle.HIGHEST_PROTOCOL)

        def send():
            try:
                self._proc.stdin.write(payload)
                self._proc.stdin.close()
            except (OSError, ValueError):
                pass

        self._sender = threading.Thread(target=send, name="uavmission-image-worker", daemon=True)
        self._sender.start()

    def png(self, name: str, path: Path) -> None:
        """Write the child's ``name`` (``map.png``, ``convergence.png``) to ``path``."""
        if self._pngs is None:
            self._pngs = self._collect()
        if name not in self._pngs:  # no child, or it failed: draw here
            self._pngs.update(render(plot_view(self._plan), convergence_title(self._plan)))
        Path(path).write_bytes(self._pngs[name])

    def _collect(self) -> dict[str, bytes]:
        if self._proc is None:
            return {}
        try:
            if self._sender is not None:  # the request is written (and stdin closed) before the reply is read
                self._sender.join(_TIMEOUT_S)
                if self._sender.is_alive():
                    raise subprocess.TimeoutExpired("image worker", _TIMEOUT_S)
                self._proc.stdin = None  # closed by the sender: communicate() must not flush it
            data, _ = self._proc.communicate(timeout=_TIMEOUT_S)
            if self._proc.returncode == 0:
                return pickle.loads(data)
            log.debug("image worker exited %s; drawing here", self._proc.returncode)
        except (subprocess.TimeoutExpired, pickle.UnpicklingError, EOFError, OSError, ValueError) as exc:
            log.debug("image worker failed (%s); drawing here", exc)
        self.close()
        return {}

    def close(self) -> None:
        """Stop the child if it still runs (on every way out of the command)."""
        proc, self._proc = self._proc, None
        if proc is not None and proc.poll() is None:
            proc.kill()
            proc.wait()
        for f in () if proc is None else (proc.stdin, proc.stdout):
            if f is None:
                continue
            try:
                f.close()
            except (OSError, ValueError):
                pass


def _cpu_free(setting: str) -> bool:
    if setting in ("0", "1"):
        return setting == "1"
    cpus = usable_cpus()
    if cpus < 2:
        return False
    busy = _others_running()
    if busy is None:
        try:
            busy = os.getloadavg()[0]
        except (AttributeError, OSError):  # no load average (Windows): assume the machine is ours
            busy = 0.0
    return busy <= cpus - 1


def _others_running() -> float | None:
    """How many other tasks run or wait for a CPU at this moment (Linux: ``/proc/loadavg``'s
    runnable count, less this process), or None where it cannot be read.  A moment's count, not
    the minute's load average, which still counts a command that has just ended."""
    try:
        with open("/proc/loadavg", encoding="ascii") as f:
            return max(float(f.read().split()[3].split("/")[0]) - 1.0, 0.0)
    except (OSError, IndexError, ValueError):
        return None


def _warm_up() -> None:
    """Import the figure code and draw a small figure with text (loads the fonts)."""
    from matplotlib.figure import Figure

    from . import plots  # noqa: F401
    from ..plotstyle import save_png

    fig = Figure(figsize=(1, 1), dpi=20)
    fig.add_subplot().set_title("0")
    save_png(fig, io.BytesIO(), dpi=20)


def serve() -> None:  # pragma: no cover  (the child; tests/test_image_worker.py runs it)
    """The child: warm up, read one request on stdin, write the PNGs on stdout."""
    try:
        _warm_up()
        view, title = pickle.loads(sys.stdin.buffer.read())
        out = pickle.dumps(_render_two_ways(view, title), protocol=pickle.HIGHEST_PROTOCOL)
        sys.stdout.buffer.write(out)
        sys.stdout.buffer.flush()
        # The reply is complete: end now, without the interpreter's teardown of matplotlib and
        # numpy (a tenth of a second the parent would wait for, reading to the end of the pipe).
        os._exit(0)
    except KeyboardInterrupt:  # Ctrl-C reaches the whole process group: the parent reports it
        os._exit(130)
