"""Figures for the reproduction report (matplotlib, headless). Plotting only: no computation here.

matplotlib is imported when a figure is made, through its object interface
(`matplotlib.figure.Figure`, PNG through the Agg canvas): no pyplot state and
no backend switched for the rest of the process.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

DPI = 110


def _figure(figsize: tuple[float, float]):
    from matplotlib.figure import Figure

    return Figure(figsize=figsize)


def _cmap(name: str):
    import matplotlib

    return matplotlib.colormaps[name]


def _save(fig, path: Path) -> Path:
    fig.tight_layout()
    fig.savefig(path, dpi=DPI)
    return path


def _labels(ax, xlabel: str, ylabel: str, legend: bool = True) -> None:
    ax.set_xlabel(xlabel)
    ax.set_ylabel(ylabel)
    ax.grid(alpha=0.3)
    if legend:
        ax.legend(fontsize=8)


def connection_field(path: Path, ax1, ax2, field, grad, potential, title: str) -> Path:
    """A^x with its curl-free part grad P, the remainder, and the potential (shape axes in deg)."""
    deg1, deg2 = np.degrees(ax1), np.degrees(ax2)
    X, Y = np.meshgrid(deg1, deg2, indexing="ij")
    fig = _figure(figsize=(16, 4.2))
    axes = fig.subplots(1, 4)
    # one arrow scale for the three panels, so the remainder shows its true size
    cell = min(np.diff(deg1).min(), np.diff(deg2).min())
    scale = np.hypot(field[..., 0], field[..., 1]).max() / (0.9 * cell) or 1.0
    rem = field - grad
    ratio = np.hypot(field[..., 0], field[..., 1]).max() / max(np.hypot(rem[..., 0], rem[..., 1]).max(), 1e-300)
    gain = max(1, int(10 ** np.floor(np.log10(ratio)))) if ratio >= 10 else 1
    for ax, (vec, name) in zip(axes[:3], [(field, "A^x (connection)"), (grad, "grad P^x (curl-free part)"),
                                           (gain * rem, "A^x - grad P^x (remainder)" +
                                            (f", x{gain}" if gain > 1 else ""))], strict=True):
        ax.quiver(X, Y, vec[..., 0], vec[..., 1], np.hypot(vec[..., 0], vec[..., 1]), cmap="viridis",
                  angles="xy", scale_units="xy", scale=scale)
        ax.set_title(name)
        ax.set_xlabel("alpha1 / w1 (deg)")
        ax.set_aspect("equal")
    axes[0].set_ylabel("alpha2 / w2 (deg)")
    cs = axes[3].contourf(X, Y, potential, 20, cmap="coolwarm")
    fig.colorbar(cs, ax=axes[3], label="P^x (m)")
    axes[3].set_title("potential P^x")
    axes[3].set_aspect("equal")
    fig.suptitle(title)
    return _save(fig, path)


def gait_on_shape_space(path: Path, panels: list[dict]) -> Path:
    """Each gait: the circle coloured by arc, switch shapes marked, stance legs listed."""
    fig = _figure(figsize=(5 * len(panels), 5))
    axes = fig.subplots(1, len(panels), squeeze=False)
    for ax, p in zip(axes[0], panels, strict=True):
        shapes = np.degrees(p["shapes"])
        m = len(shapes)
        closed = np.vstack([shapes, shapes[:1]])
        cmap = _cmap("tab10")
        for k, arc in enumerate(p["arcs"]):
            idx = (arc["start_sample"] + np.arange(arc["samples"] + 1)) % m
            seg = closed[np.r_[idx[:-1], idx[-1] if idx[-1] else m]]
            ax.plot(seg[:, 0], seg[:, 1], "-", lw=4, color=cmap(k % 10),
                    label=f"{k}: {' '.join(arc['stance_legs'])}")
        sw = np.array([shapes[j] for j in p["switch_indices"]]) if p["switch_indices"] else np.zeros((0, 2))
        ax.plot(sw[:, 0], sw[:, 1], "ko", ms=6)
        ax.annotate("start", shapes[0], textcoords="offset points", xytext=(5, 5))
        ax.set_title(p["title"], fontsize=10)
        ax.set_xlabel("alpha1 / w1 (deg)")
        ax.set_ylabel("alpha2 / w2 (deg)")
        ax.set_aspect("equal")
        ax.legend(fontsize=6, loc="center")
    return _save(fig, path)


def displacement_vs_switches(path: Path, series: dict[str, dict[str, list]]) -> Path:
    """Displacement along the direction against N0: predictions and simulation, per study."""
    fig = _figure(figsize=(5 * len(series), 4))
    axes = fig.subplots(1, len(series), squeeze=False)
    for ax, (title, s) in zip(axes[0], series.items(), strict=True):
        for key, style in (("potential", "o-"), ("line", "s--"), ("simulated", "^-"), ("pair", "d:")):
            if key in s:
                ax.plot(s["n0"], s[key], style, label=key)
        ax.set_title(title)
        _labels(ax, "contact switches N0", "BL / cycle along the direction")
    return _save(fig, path)


def body_tracks(path: Path, tracks: list[dict]) -> Path:
    """Simulated geometric-centre tracks (world frame of the start pose) over several cycles, in BL."""
    fig = _figure(figsize=(6, 6))
    ax = fig.subplots()
    for t in tracks:
        pose = t["pose"] / t["body_length"]
        ax.plot(pose[:, 0], pose[:, 1], label=t["label"])
        ends = pose[t["cycle_ends"]]
        ax.plot(ends[:, 0], ends[:, 1], "k.", ms=5)
    ax.plot([0], [0], "ks")
    ax.set_aspect("equal")
    _labels(ax, "x (BL, start pose forward)", "y (BL, start pose left)")
    return _save(fig, path)
