"""A figure without pyplot, saved as a small palette PNG: the canvas of every drawn figure."""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, cast

if TYPE_CHECKING:
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

DPI = 100


def figure(width: float, height: float) -> Figure:
    """An empty figure on an Agg canvas. matplotlib is imported here, when a figure is drawn:
    the modules that draw are imported by commands that never do (a second or more of start-up
    on a busy machine)."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(width, height), layout="constrained")
    FigureCanvasAgg(fig)  # no pyplot: no global state, any backend
    return fig


def save(fig: Figure, path: Path) -> Path:
    """Write a small PNG: rendered at :data:`DPI`, stored with a 256-colour palette (the
    figures are flat colours and lines; a third of the size of full colour, which the
    committed figures in docs/figures/ need to stay under 200 kB)."""
    from PIL import Image

    path.parent.mkdir(parents=True, exist_ok=True)
    fig.set_dpi(DPI)
    canvas = cast("FigureCanvasAgg", fig.canvas)  # figure() gave it an Agg canvas
    canvas.draw()
    image = Image.frombuffer("RGBA", canvas.get_width_height(), canvas.buffer_rgba())
    palette = image.convert("RGB").quantize(colors=256, method=Image.Quantize.MEDIANCUT)
    tmp = path.with_name(f".tmp-{path.name}")
    try:
        palette.save(tmp, format="PNG", optimize=True)
        tmp.replace(path)
    finally:
        tmp.unlink(missing_ok=True)
    fig.clear()
    return path
