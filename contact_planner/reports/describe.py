"""Human-readable text of gaits and displacements (CLI, demo)."""

from __future__ import annotations

from contact_planner.core.displacement import Displacement
from contact_planner.core.gait import Gait, sequence_names


def fmt_displacement(p: Displacement) -> str:
    return f"dx {p.dx_bl:+.4f} BL, dy {p.dy_bl:+.4f} BL, dtheta {p.dtheta_rad:+.4f} rad"


def describe_gait(g: Gait, title: str = "gait") -> str:
    lines = [f"{title}: {g.robot} {g.direction} ({g.field_model} model, {g.path.describe()})",
             f"  solver     {g.solver} ({g.solve_time_s * 1e3:.2f} ms), objective {g.objective:.6g}",
             f"  predicted  {fmt_displacement(g.predicted)} per cycle",
             f"  switches   {len(g.switch_indices)} at samples {g.switch_indices}",
             "  arc  start  samples  stance legs"]
    for i, a in enumerate(g.arcs()):
        lines.append(f"  {i:>3}  {a['start_sample']:>5}  {a['samples']:>7}  {' '.join(a['stance_legs'])}")
    return "\n".join(lines)


def fmt_sequence(gaits: list[Gait], partner: Gait | None) -> str:
    """The executed cycles as letters: A the gait, B its partner ("A B B A")."""
    return " ".join("B" if n == "partner" else "A" for n in sequence_names(gaits, partner))
