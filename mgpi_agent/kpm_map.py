"""The KPM-gate map (the paper's Figure 7, "Social Attention of KPM Gate").

The learned gate ``K(g, l)`` evaluated for a neighbour at every point of a fine grid
around an agent ``m``, with both gazes fixed, drawn as a heat map (warmer = higher
``K``) with a colour bar, the agent (magenta disc, gaze arrow) and black circles of
constant distance.

Frame: the agent stands at the origin. By default it looks along **+x** (the
observation frame of ``social_party_v0``, where every observer's gaze is +x);
``agent_looks="-x"`` draws the paper's view (agent looking -x). The neighbour's
gaze is given relative to the agent's (``neighbour_gaze_deg``, counter-clockwise):
the default 180 degrees means the neighbour faces back toward the agent (the paper's
``g^m = [-1, 0]``, ``g^n = [+1, 0]``); ``face_agent=True`` instead turns the neighbour
at every grid point to look at the agent.

``mgpi kpm-map --checkpoint PATH | --gate PATH --out PNG`` is its command.
"""

from __future__ import annotations

import argparse
import os
from typing import Any

import numpy as np

from mgpi_agent import _cli
from mgpi_agent.run import load_run
from social_party_env._io import check_figure_path, save_figure

__all__ = ["add_kpm_map", "gate_grid", "gate_to_map", "save_kpm_map"]

#: ``--agent-looks`` words (``-x`` alone would read as an option) and their drawing frames.
AGENT_LOOKS_WORDS = {"right": "+x", "left": "-x", "+x": "+x", "-x": "-x"}


def gate_to_map(checkpoint: str | os.PathLike[str] | None = None, gate: str | os.PathLike[str] | None = None) -> Any:
    """A :class:`~mgpi_agent.groups.gate.NumpyKPMGate` from a checkpoint, or a gate (or gate
    ensemble) JSON file.

    Raises:
        ValueError: neither or both given, or the checkpoint's architecture has no KPM gate.
        FileNotFoundError: no such file.
    """
    from mgpi_agent.groups import gate as gate_files
    from mgpi_agent.groups.gate import NumpyKPMGate

    if (checkpoint is None) == (gate is None):
        raise ValueError("give exactly one of a checkpoint (--checkpoint) or a gate JSON file (--gate)")
    if gate is not None:
        return gate_files.load_gate(gate)
    run = load_run(checkpoint)
    try:
        return NumpyKPMGate.from_model(run.model, {"checkpoint": str(checkpoint),
                                                   "architecture": run.model_config.architecture})
    except ValueError as error:
        raise ValueError(f"{checkpoint}: {error} (mgpi, nso and histkpm have one)") from None


def gate_grid(
    gate: Any,
    extent_m: float = 2.5,
    resolution_m: float = 0.025,
    neighbour_gaze_deg: float = 180.0,
    face_agent: bool = False,
    agent_looks: str = "+x",
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(xs, ys, K)``: gate outputs ``K[iy, ix]`` for a neighbour at ``(xs[ix], ys[iy])``.

    Coordinates are those of the drawing (agent at the origin, looking ``agent_looks``).
    """
    if agent_looks not in ("+x", "-x"):
        raise ValueError(f"agent_looks must be '+x' or '-x', got {agent_looks!r}")
    if not extent_m > 0 or not resolution_m > 0:
        raise ValueError("extent_m and resolution_m must be > 0")
    n = int(round(2 * extent_m / resolution_m)) + 1
    xs = np.linspace(-extent_m, extent_m, n)
    ys = np.linspace(-extent_m, extent_m, n)
    X, Y = np.meshgrid(xs, ys)
    points = np.stack([X, Y], axis=-1)
    sign = 1.0 if agent_looks == "+x" else -1.0
    rel_pos = sign * points  # rotating the drawing by 180 degrees puts the agent's gaze along +x
    if face_agent:
        norm = np.linalg.norm(rel_pos, axis=-1, keepdims=True)
        rel_gaze = np.where(norm > 1e-9, -rel_pos / np.maximum(norm, 1e-9), np.array([-1.0, 0.0]))
    else:
        angle = np.deg2rad(neighbour_gaze_deg)
        rel_gaze = np.broadcast_to(np.array([np.cos(angle), np.sin(angle)]), rel_pos.shape)
    values = np.asarray(gate(rel_gaze, rel_pos), dtype=np.float64)
    return xs, ys, values


def save_kpm_map(
    gate: Any,
    path: str | os.PathLike[str],
    extent_m: float = 2.5,
    resolution_m: float = 0.025,
    neighbour_gaze_deg: float = 180.0,
    face_agent: bool = False,
    agent_looks: str = "+x",
    title: str | None = None,
    dpi: int = 90,
) -> dict[str, Any]:
    """Draw the map to ``path`` (PNG, written atomically); returns summary numbers."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    xs, ys, values = gate_grid(gate, extent_m, resolution_m, neighbour_gaze_deg, face_agent, agent_looks)
    sign = 1.0 if agent_looks == "+x" else -1.0
    figure, axes = plt.subplots(figsize=(5.6, 4.6))
    image = axes.imshow(values, origin="lower", extent=(xs[0], xs[-1], ys[0], ys[-1]), vmin=0.0, vmax=1.0,
                        cmap="jet", interpolation="bilinear")
    for radius in (0.5, 1.0, 1.5, 2.0):
        if radius < extent_m:
            axes.add_patch(plt.Circle((0, 0), radius, fill=False, color="black", linewidth=0.8))
    axes.add_patch(plt.Circle((0, 0), 0.15, color="magenta", zorder=3))
    axes.annotate("", xy=(sign * 0.5, 0), xytext=(0, 0),
                  arrowprops={"arrowstyle": "-|>", "color": "magenta", "lw": 2}, zorder=4)
    # the neighbour's fixed gaze, drawn on a coarse grid of small white arrows
    coarse = np.linspace(-extent_m * 0.8, extent_m * 0.8, 5)
    cx, cy = np.meshgrid(coarse, coarse)
    if face_agent:
        norm = np.maximum(np.hypot(cx, cy), 1e-9)
        u, v = -cx / norm, -cy / norm
    else:
        angle = np.deg2rad(neighbour_gaze_deg)
        u = np.full_like(cx, sign * np.cos(angle))
        v = np.full_like(cy, sign * np.sin(angle))
    axes.quiver(cx, cy, u, v, color="white", scale=18, width=0.006, alpha=0.8)
    figure.colorbar(image, ax=axes, fraction=0.046, label="KPM gate output K")
    gaze_text = "neighbour looks at agent" if face_agent else f"neighbour gaze {neighbour_gaze_deg:g}° from agent's"
    axes.set_title(title or f"KPM gate: agent (magenta) looks {agent_looks}; {gaze_text}", fontsize=9)
    axes.set_xlabel("neighbour x (m)")
    axes.set_ylabel("neighbour y (m)")
    figure.tight_layout()
    try:
        path = save_figure(figure, path, dpi=dpi, what="the KPM map's file")
    finally:
        plt.close(figure)
    ahead = float(values[np.argmin(np.abs(ys)), np.argmin(np.abs(xs - sign * 1.0))])
    behind = float(values[np.argmin(np.abs(ys)), np.argmin(np.abs(xs + sign * 1.0))])
    far = float(values[np.argmin(np.abs(ys)), np.argmin(np.abs(xs - sign * (extent_m * 0.95)))])
    return {
        "png": str(path),
        "agent_looks": agent_looks,
        "neighbour_gaze_deg": None if face_agent else neighbour_gaze_deg,
        "face_agent": face_agent,
        "extent_m": extent_m,
        "resolution_m": resolution_m,
        "k_min": float(values.min()),
        "k_max": float(values.max()),
        "k_mean": float(values.mean()),
        "k_1m_ahead": ahead,
        "k_1m_behind": behind,
        "k_far_ahead": far,
    }


# --------------------------------------------------------------------------- command


def add_kpm_map(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser(
        "kpm-map", formatter_class=_cli.Formatter, help="draw the learned KPM gate around an agent (paper Fig. 7)",
        description="Gate output for a neighbour at every point of a grid around the agent (at the origin), "
        "both gazes fixed, as a PNG with a colour bar.",
    )
    source = parser.add_mutually_exclusive_group(required=True)
    source.add_argument("--checkpoint", help="checkpoint.pt of an mgpi (or nso) training run")
    source.add_argument("--gate", help="a KPM gate JSON file (NumpyKPMGate.save)")
    parser.add_argument("--out", required=True, help="figure to write (.png, .pdf or .svg)")
    parser.add_argument("--extent", type=float, default=2.5, help="half-width of the grid (metres)")
    parser.add_argument("--resolution", type=float, default=0.025, help="grid step (metres)")
    parser.add_argument("--neighbour-gaze", type=float, default=180.0,
                        help="neighbour's gaze relative to the agent's, degrees counter-clockwise "
                        "(180: facing back toward the agent)")
    parser.add_argument("--face-agent", action="store_true",
                        help="turn the neighbour at every grid point to look at the agent instead")
    parser.add_argument("--agent-looks", choices=sorted(AGENT_LOOKS_WORDS), default="right",
                        help="drawing frame: the agent looks right, along +x (the env's frame), or left, "
                        "along -x (the paper's figure)")
    parser.add_argument("--dpi", type=int, default=90, help="resolution of the figure (dots per inch)")
    _cli.add_json_option(parser)
    parser.set_defaults(func=run_kpm_map)


def run_kpm_map(args: argparse.Namespace) -> int:
    check_figure_path(args.out, "--out")  # before the gate is loaded
    gate = gate_to_map(args.checkpoint, args.gate)
    summary = save_kpm_map(gate, args.out, args.extent, args.resolution, args.neighbour_gaze, args.face_agent,
                           AGENT_LOOKS_WORDS[args.agent_looks], dpi=args.dpi)
    print(f"wrote {summary['png']}: K in [{summary['k_min']:.3f}, {summary['k_max']:.3f}], "
          f"1 m ahead {summary['k_1m_ahead']:.3f}, 1 m behind {summary['k_1m_behind']:.3f}")
    _cli.report_json(args, summary)
    return 0
