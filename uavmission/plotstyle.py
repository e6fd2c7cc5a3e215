"""The drawing style both figure modules share: the map of a plan
(:mod:`uavmission.planner.plots`) and ``validation.png``
(:mod:`uavmission.validate.plots`).

Colours, the hill-shaded terrain, the grown-obstacle outlines, the terminal
zone, the axes of a map and the Agg PNG writer.  matplotlib and numpy only:
importing this module loads neither numba nor the planner, so ``validate``
can draw without them.  Like the figure modules it uses matplotlib's object
API (``Figure`` + ``FigureCanvasAgg``), never ``pyplot`` or the global backend.
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
from matplotlib import colors as mcolors
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.colors import LightSource
from matplotlib.lines import Line2D
from matplotlib.patches import Circle, Patch

if TYPE_CHECKING:  # pragma: no cover
    from matplotlib.axes import Axes
    from matplotlib.figure import Figure

    from .terrain import Terrain

__all__ = [
    "SEA_RGB", "LAND_CMAP", "UAV_COLORS", "OBSTACLE_COLOR", "OUTLINE_STYLES", "TERMINAL_DASHES",
    "uav_color", "terrain_rgb", "cell_centres", "draw_terrain", "obstacle_outline", "sea_patch",
    "terminal_zone", "style_map_axes", "save_png",
]

SEA_RGB = np.array(mcolors.to_rgb("#a9cfe8"))
LAND_CMAP = mcolors.LinearSegmentedColormap.from_list(
    "land", ["#e8dfb0", "#b5c98a", "#7aa35a", "#9c8552", "#c9b9a6", "#f4f1ec"])
UAV_COLORS = ("#d62728", "#1f4fd6", "#ff7f0e", "#9400d3", "#008b8b", "#e377c2",
              "#5a3d1e", "#000000", "#6b8e00", "#17becf")
#: Colour of the grown-obstacle outlines.
OBSTACLE_COLOR = "#3a0000"
#: Line styles of successive distinct obstacle outlines (one per altitude).
OUTLINE_STYLES = ("-", "--", ":", "-.")
#: Dash pattern of the terminal-zone circle.
TERMINAL_DASHES = (0, (6, 4))


def uav_color(j: int) -> str:
    """The colour of UAV ``j`` (cycling through :data:`UAV_COLORS`)."""
    return UAV_COLORS[j % len(UAV_COLORS)]


def terrain_rgb(elev: np.ndarray, cell_m: float) -> tuple[np.ndarray, float]:
    """Hill-shaded land over a flat sea colour; returns ``(rgb (ny, nx, 3), max elevation)``."""
    elev = np.asarray(elev, dtype=float)
    top = float(np.nanmax(elev)) if elev.size else 0.0
    land = elev > 0.0
    rgb = np.empty(elev.shape + (3,))
    rgb[...] = SEA_RGB
    if top > 0.0 and land.any():
        norm = elev / top
        base = LAND_CMAP(norm)[..., :3]
        ls = LightSource(azdeg=315, altdeg=45)
        # Row 0 is south but LightSource assumes row 0 at the top: flip in and out.
        shaded = ls.shade_rgb(base[::-1], elev[::-1], fraction=1.0, blend_mode="soft",
                              vert_exag=1.0, dx=cell_m, dy=cell_m)[::-1]
        rgb[land] = shaded[land][:, :3]
    return rgb, top


def cell_centres(terrain: "Terrain") -> tuple[np.ndarray, np.ndarray]:
    """The ENU east (``nx``) and north (``ny``) coordinates of the cell centres,
    as 1-D arrays (the axes of a contour plot)."""
    ny, nx = terrain.shape
    ce = terrain.east0_m + (np.arange(nx) + 0.5) * terrain.cell_m
    cn = terrain.north0_m + (np.arange(ny) + 0.5) * terrain.cell_m
    return ce, cn


def draw_terrain(ax: "Axes", terrain: "Terrain") -> float:
    """The hill-shaded terrain as the bottom layer of ``ax``; returns the
    highest elevation (0 when there is no land)."""
    w, s, e, n = terrain.extent_m
    rgb, top = terrain_rgb(terrain.elevation_m, terrain.cell_m)
    ax.imshow(rgb, origin="lower", extent=(w, e, s, n), interpolation="bilinear", zorder=0)
    return top


def obstacle_outline(ax: "Axes", ce: np.ndarray, cn: np.ndarray, mask: np.ndarray, *, ls, lw: float,
                     label: str) -> Line2D:
    """The outline of the obstacle ``mask`` (cells at ``ce`` x ``cn``); returns its legend handle."""
    ax.contour(ce, cn, mask.astype(float), levels=[0.5], colors=OBSTACLE_COLOR, linewidths=lw,
               linestyles=ls, zorder=2)
    return Line2D([], [], color=OBSTACLE_COLOR, lw=lw, ls=ls, label=label)


def sea_patch() -> Patch:
    """The legend handle of the sea."""
    return Patch(fc=SEA_RGB, ec="0.5", label="sea")


def terminal_zone(ax: "Axes", centre, radius_m: float, *, lw: float) -> Line2D:
    """The dashed circle of the terminal zone around ``centre``; returns its legend handle."""
    ax.add_patch(Circle(tuple(centre), radius_m, fill=False, ls=TERMINAL_DASHES, lw=lw, ec="k", zorder=3))
    return Line2D([], [], color="k", lw=lw, ls=TERMINAL_DASHES, label=f"terminal zone (r = {radius_m:.0f} m)")


def style_map_axes(ax: "Axes", km: bool = False) -> None:
    """Equal aspect, ENU axis labels (plain metres, or ``km``: kilometres) and a faint grid."""
    ax.set_aspect("equal")
    if km:
        from matplotlib.ticker import FuncFormatter

        fmt = FuncFormatter(lambda v, _pos: f"{v / 1000:g}")
        ax.xaxis.set_major_formatter(fmt)
        ax.yaxis.set_major_formatter(fmt)
        ax.set_xlabel("east of the origin (km)")
        ax.set_ylabel("north of the origin (km)")
    else:
        ax.set_xlabel("east (m)")
        ax.set_ylabel("north (m)")
        ax.ticklabel_format(style="plain", useOffset=False)
    ax.grid(True, color="k", alpha=0.12, lw=0.6)


def save_png(fig: "Figure", path, dpi: float = 100) -> None:
    """Render ``fig`` on an Agg canvas and write it to ``path`` (or a binary file object) as PNG."""
    FigureCanvasAgg(fig)
    # zlib level 1: a third of the encoding time of the default, for files about 1.5x larger.
    fig.savefig(path if hasattr(path, "write") else str(Path(path)), dpi=dpi, format="png",
                pil_kwargs={"compress_level": 1})
