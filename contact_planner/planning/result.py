"""What a plan returns: the planned gait, its partner, and the cycles the request executes."""

from __future__ import annotations

from dataclasses import dataclass, field

from contact_planner.core import gait as gaitmod
from contact_planner.core.displacement import Displacement
from contact_planner.core.gait import Gait
from contact_planner.planning.request import PlanRequest


@dataclass
class PlanResult:
    """A planned gait, its partner (with `pair`), and the cycles a request executes."""

    request: PlanRequest
    gait: Gait
    partner: Gait | None = None
    pair_kind: str = ""
    extra: dict = field(default_factory=dict)
    verified: dict | None = None  # physics.verify.verify_result of the executed cycles (request.verify)
    alternatives: list[PlanResult] = field(default_factory=list, repr=False)  # a search's runners-up, best
    # first by the model (true_dispatch.alternatives); physics.repair ranks them in MuJoCo; not in the JSON

    @property
    def sequence(self) -> list[Gait]:
        """The executed cycles (gait.cycle_sequence: A B B A ... with a partner)."""
        return gaitmod.cycle_sequence(self.gait, self.partner, self.request.cycles)

    @property
    def pair_predicted(self) -> Displacement | None:
        """Predicted gait then partner (start frame of the gait); None without a partner."""
        return None if self.partner is None else self.gait.predicted.compose(self.partner.predicted)

    def predicted_sequence(self) -> Displacement:
        """Predicted displacement of the executed cycles (start frame of the first)."""
        return gaitmod.predicted_sequence(self.sequence)

    def verified_text(self) -> str:
        """The MuJoCo cycle of a verified plan, its bounds and its repair, in one line ('' unverified)."""
        v = self.verified
        if v is None:
            return ""
        d = v["per_cycle"]
        text = (f"{d['dx_bl']:+.3f} {d['dy_bl']:+.3f} BL {d['dtheta_rad']:+.3f} rad per cycle, prediction "
                f"{v['prediction_error']:.0%} off, " + ("straight and upright" if v.get("meets_bounds") else
                                                       "outside the bounds: " + "; ".join(v.get("problems", []))))
        rep = self.gait.notes.get("mujoco_repair")
        if rep is not None:
            text += f"; repaired ({', '.join(s['step'] for s in rep['steps'])}): {rep['note']}"
        return text

    def to_dict(self) -> dict:
        d = self.gait.to_dict()
        d["cycles"] = self.request.cycles
        d["sequence"] = gaitmod.sequence_names(self.sequence, self.partner)
        d["predicted_sequence"] = self.predicted_sequence().to_dict()
        if self.partner is not None:
            assert self.pair_predicted is not None
            d["pair"] = {"kind": self.pair_kind, "partner": self.partner.to_dict(),
                         "predicted_per_pair": self.pair_predicted.to_dict(), **self.extra}
        if self.verified is not None:  # physics.verify.verify_result: MuJoCo's mean cycle is the expectation
            d["verified"] = self.verified
            d["expected"] = Displacement.from_dict(self.verified["per_cycle"]).to_dict()
        return d
