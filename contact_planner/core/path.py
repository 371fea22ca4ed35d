"""Closed gait paths in shape space: the one place a gait path is written.

A path is a closed curve r(tau), tau in [0, 2 pi), in the robot's two shape
coordinates (rad), written as a finite Fourier series

    r_q(tau) = c_q + sum_h ( C[h, q] cos(h tau) + S[h, q] sin(h tau) ),  h = 1..H,

sampled at tau_j = 2 pi j / samples and traversed one way round (segment j
runs from r_j to r_{j+1 mod samples}). Kinds:
- circle (radius R, centre c): r = c + R (sin tau, cos tau), the paper's path
  (for the hexapod alpha1 = R sin tau, alpha2 = R cos tau);
- ellipse (semi-axes a, b, centre c, rotation phi): r = c + Rot(phi) (a sin tau, b cos tau);
- fourier (per harmonic h: (C1, S1, C2, S2)), centre c.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Protocol

import numpy as np

KINDS = ("circle", "ellipse", "fourier")
MAX_HARMONICS = 8
MAX_SPEC_CHARS = 640  # a fourier: spec of MAX_HARMONICS harmonics at 9 digits: 34 numbers of <= 16 chars
MAX_SPEC_DEG = 360.0  # every number of a path spec (and a heading) lies in [-360, 360] degrees
_DECIMAL = re.compile(r"[+-]?(?:[0-9]+(?:\.[0-9]*)?|\.[0-9]+)")  # ASCII digits only: no exponent, no _, no inf


def plain_decimal(text: str, lo: float = -MAX_SPEC_DEG, hi: float = MAX_SPEC_DEG, what: str = "number") -> float:
    """A plain ASCII decimal ("30", "-12.5", ".5") within [lo, hi]; ValueError naming `what` otherwise.

    Stricter than float(): no exponent ("1e300"), no digit separators ("6_0"), no non-ASCII digits
    ("３０", "٦٠"), no inf or nan, at most 32 characters."""
    t = str(text).strip()
    if len(t) > 32 or not _DECIMAL.fullmatch(t):
        raise ValueError(f"{what} {t[:40]!r}: a plain decimal number expected (ASCII digits, optional sign and "
                         f"point, no exponent)")
    v = float(t)
    if not lo <= v <= hi:
        raise ValueError(f"{what} {t!r} out of range [{lo:g}, {hi:g}]")
    return v


def _deg_text(v: float) -> str:
    """A plain decimal of v rad in degrees to 1e-9 deg (what plain_decimal reads back)."""
    text = f"{math.degrees(v):.9f}".rstrip("0").rstrip(".")
    return "0" if text in ("-0", "") else text


@dataclass(frozen=True)
class ShapePath:
    """A closed shape path (rad) with its sampling; build it with circle / ellipse / fourier / from_spec."""

    kind: str
    samples: int
    centre: tuple[float, float] = (0.0, 0.0)
    radius: float = 0.0  # circle
    semi_axes: tuple[float, float] = (0.0, 0.0)  # ellipse, along shape 1 and 2 before the rotation
    rotation: float = 0.0  # ellipse, rad
    harmonics: tuple[tuple[float, float, float, float], ...] = ()  # fourier: (C1, S1, C2, S2) per h

    def __post_init__(self) -> None:
        if self.kind not in KINDS:
            raise ValueError(f"unknown path kind {self.kind!r} (expected {', '.join(KINDS)})")
        if isinstance(self.samples, bool) or not isinstance(self.samples, (int, np.integer)) or self.samples < 4:
            raise ValueError(f"need at least 4 samples on the gait path, got {self.samples!r}")
        values = [*self.centre, self.radius, *self.semi_axes, self.rotation,
                  *(v for h in self.harmonics for v in h)]
        if not all(math.isfinite(v) for v in values):
            raise ValueError("path parameters must be finite")
        if self.kind == "circle" and not self.radius > 0:
            raise ValueError(f"circle radius must be > 0, got {self.radius}")
        if self.kind == "ellipse" and not (self.semi_axes[0] > 0 and self.semi_axes[1] > 0):
            raise ValueError(f"ellipse semi-axes must be > 0, got {self.semi_axes}")
        if self.kind == "fourier" and not 1 <= len(self.harmonics) <= MAX_HARMONICS:
            raise ValueError(f"a Fourier path has 1..{MAX_HARMONICS} harmonics, got {len(self.harmonics)}")

    # ------------------------------------------------------------------ constructors
    @classmethod
    def circle(cls, radius: float, samples: int, centre: tuple[float, float] = (0.0, 0.0)) -> ShapePath:
        return cls("circle", int(samples), (float(centre[0]), float(centre[1])), radius=float(radius))

    @classmethod
    def ellipse(cls, a: float, b: float, samples: int, centre: tuple[float, float] = (0.0, 0.0),
                rotation: float = 0.0) -> ShapePath:
        return cls("ellipse", int(samples), (float(centre[0]), float(centre[1])),
                   semi_axes=(float(a), float(b)), rotation=float(rotation))

    @classmethod
    def fourier(cls, harmonics, samples: int, centre: tuple[float, float] = (0.0, 0.0)) -> ShapePath:
        h = tuple(tuple(float(v) for v in row) for row in harmonics)
        if any(len(row) != 4 for row in h):
            raise ValueError("each Fourier harmonic has four coefficients (C1, S1, C2, S2)")
        return cls("fourier", int(samples), (float(centre[0]), float(centre[1])), harmonics=h)  # type: ignore[arg-type]

    @classmethod
    def from_spec(cls, spec: str, samples: int) -> ShapePath:
        """"circle:R[,c1,c2]", "ellipse:A,B[,c1,c2[,phi]]" or "fourier:C1,S1,C2,S2[,...][;c1,c2]" (4 numbers per
        harmonic), all in degrees: plain ASCII decimals in [-360, 360] (`plain_decimal`). A file is never read
        here (see `spec_from_file`)."""
        text = str(spec).strip().lower()
        if len(text) > MAX_SPEC_CHARS:
            raise ValueError(f"path spec longer than {MAX_SPEC_CHARS} characters")
        kind, _, rest = text.partition(":")
        centre_text = ""
        if kind == "fourier":
            rest, _, centre_text = rest.partition(";")
        try:
            deg = lambda v: math.radians(plain_decimal(v, what="number"))  # noqa: E731
            centre_f = [deg(v) for v in centre_text.split(",")] if centre_text.strip() else [0.0, 0.0]
            nums = [deg(v) for v in rest.split(",")] if rest.strip() else []
        except ValueError as exc:
            raise ValueError(f"path spec {text[:40]!r}: numbers in degrees expected ({exc})") from None
        if kind == "circle" and len(nums) in (1, 3):
            return cls.circle(nums[0], samples, (nums[1], nums[2]) if len(nums) == 3 else (0.0, 0.0))
        if kind == "fourier" and nums and len(nums) % 4 == 0 and len(centre_f) == 2:
            return cls.fourier(np.reshape(nums, (-1, 4)), samples, (centre_f[0], centre_f[1]))
        if kind == "ellipse" and len(nums) in (2, 4, 5):
            centre = (nums[2], nums[3]) if len(nums) >= 4 else (0.0, 0.0)
            return cls.ellipse(nums[0], nums[1], samples, centre, nums[4] if len(nums) == 5 else 0.0)
        raise ValueError(f"path spec {text[:40]!r}: expected circle:R[,c1,c2], ellipse:A,B[,c1,c2[,phi]] or "
                         f"fourier:C1,S1,C2,S2[,...][;c1,c2] (degrees)")

    def to_spec(self) -> str:
        """The from_spec text of this path (plain decimals in degrees, to 1e-9 deg)."""
        deg = _deg_text
        centre = ",".join(deg(c) for c in self.centre)
        if self.kind == "circle":
            return f"circle:{deg(self.radius)},{centre}"
        if self.kind == "ellipse":
            return f"ellipse:{deg(self.semi_axes[0])},{deg(self.semi_axes[1])},{centre},{deg(self.rotation)}"
        return "fourier:" + ",".join(deg(v) for h in self.harmonics for v in h) + f";{centre}"

    @classmethod
    def spec_from_file(cls, spec: str) -> str:
        """"fourier:FILE" (a gait file, JSON or YAML, or a file holding one path) -> the path's from_spec text;
        any other spec unchanged. For the command line: requests over the network never name files."""
        import yaml

        kind, _, name = str(spec).strip().partition(":")
        if kind.lower() != "fourier" or not name or not Path(name).is_file():
            return spec
        try:
            data = yaml.safe_load(Path(name).read_text())
        except (OSError, UnicodeDecodeError, yaml.YAMLError) as exc:
            raise ValueError(f"path file {name}: cannot be read as JSON or YAML ({type(exc).__name__})") from None
        d = data.get("path", data) if isinstance(data, dict) else None
        if not isinstance(d, dict):
            raise ValueError(f"path file {name}: no path (a gait file, or a mapping with kind and samples)")
        return cls.from_dict(d).to_spec()

    # ------------------------------------------------------------------ geometry
    def coefficients(self) -> tuple[np.ndarray, np.ndarray]:
        """Fourier coefficients C, S (H, 2) of harmonics h = 1..H."""
        if self.kind == "circle":
            return np.array([[0.0, self.radius]]), np.array([[self.radius, 0.0]])
        if self.kind == "ellipse":
            a, b = self.semi_axes
            c, s = math.cos(self.rotation), math.sin(self.rotation)
            # Rot(phi) (a sin, b cos): cos part (-s b, c b), sin part (c a, s a)
            return np.array([[-s * b, c * b]]), np.array([[c * a, s * a]])
        h = np.array(self.harmonics)
        return h[:, [0, 2]], h[:, [1, 3]]

    @property
    def tau(self) -> np.ndarray:
        """Sample phases (samples,) rad."""
        return 2 * np.pi * np.arange(self.samples) / self.samples

    def shapes(self, tau: np.ndarray | None = None) -> np.ndarray:
        """r(tau) (..., 2) rad; the path's samples when tau is None."""
        t = self.tau if tau is None else np.asarray(tau, float)
        cs, sn = self.coefficients()
        h = np.arange(1, len(cs) + 1)
        ht = t[..., None] * h  # (..., H)
        return np.asarray(self.centre) + np.cos(ht) @ cs + np.sin(ht) @ sn

    def velocity(self, tau: np.ndarray) -> np.ndarray:
        """dr/dtau (..., 2) in rad per rad of phase."""
        t = np.asarray(tau, float)
        cs, sn = self.coefficients()
        h = np.arange(1, len(cs) + 1)
        ht = t[..., None] * h
        return (-np.sin(ht) * h) @ cs + (np.cos(ht) * h) @ sn

    def max_abs(self, dense: int = 4096) -> np.ndarray:
        """Largest |r_q| (2,) over the path (exact for circles; dense sampling otherwise), rad."""
        if self.kind == "circle":
            return np.abs(np.asarray(self.centre)) + self.radius
        t = np.concatenate([self.tau, 2 * np.pi * np.arange(dense) / dense])
        return np.abs(self.shapes(t)).max(0)

    @property
    def is_centred_circle(self) -> bool:
        return self.kind == "circle" and self.centre == (0.0, 0.0)

    def with_samples(self, samples: int) -> ShapePath:
        from dataclasses import replace

        return replace(self, samples=int(samples))

    def describe(self) -> str:
        deg = math.degrees
        c = f" centred ({deg(self.centre[0]):.0f}, {deg(self.centre[1]):.0f}) deg" if self.centre != (0.0, 0.0) else ""
        if self.kind == "circle":
            return f"circle of radius {deg(self.radius):.0f} deg{c}, {self.samples} samples"
        if self.kind == "ellipse":
            return (f"ellipse {deg(self.semi_axes[0]):.0f} x {deg(self.semi_axes[1]):.0f} deg, rotated "
                    f"{deg(self.rotation):.0f} deg{c}, {self.samples} samples")
        return f"Fourier path of {len(self.harmonics)} harmonics{c}, {self.samples} samples"

    # ------------------------------------------------------------------ serialisation
    def to_dict(self) -> dict[str, Any]:
        d: dict[str, Any] = {"kind": self.kind, "samples": int(self.samples), "centre_rad": list(self.centre)}
        if self.kind == "circle":
            d["radius_rad"] = self.radius
        elif self.kind == "ellipse":
            d["semi_axes_rad"] = list(self.semi_axes)
            d["rotation_rad"] = self.rotation
        else:
            d["harmonics_rad"] = [list(h) for h in self.harmonics]
        return d

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> ShapePath:
        try:
            kind, samples = d["kind"], int(d["samples"])
            centre = tuple(float(v) for v in d.get("centre_rad", (0.0, 0.0)))
            if len(centre) != 2:
                raise ValueError("centre_rad needs two values")
            if kind == "circle":
                return cls.circle(float(d["radius_rad"]), samples, (centre[0], centre[1]))
            if kind == "ellipse":
                a, b = (float(v) for v in d["semi_axes_rad"])
                return cls.ellipse(a, b, samples, (centre[0], centre[1]), float(d.get("rotation_rad", 0.0)))
            return cls.fourier(d["harmonics_rad"], samples, (centre[0], centre[1]))
        except (KeyError, TypeError) as exc:
            raise ValueError(f"gait path: missing or malformed {exc}") from None


class PathLike(Protocol):
    @property
    def samples(self) -> int: ...

    def shapes(self, tau: np.ndarray | None = None) -> np.ndarray: ...

    def velocity(self, tau: np.ndarray) -> np.ndarray: ...


@dataclass(frozen=True)
class SampledPath:
    """Trigonometric interpolant r(tau) of M closed-path samples (M, 2) rad, tau_j = 2 pi j / M."""

    points: np.ndarray

    def __post_init__(self) -> None:
        p = np.asarray(self.points, float)
        if p.ndim != 2 or p.shape[1] != 2 or len(p) < 4:
            raise ValueError(f"a shape path is an (M, 2) array with M >= 4, got shape {p.shape}")
        if not np.isfinite(p).all():
            raise ValueError("the shape path has non-finite samples")
        object.__setattr__(self, "points", p)

    @property
    def samples(self) -> int:
        return len(self.points)

    @property
    def tau(self) -> np.ndarray:
        return 2 * np.pi * np.arange(self.samples) / self.samples

    def _coefficients(self) -> tuple[np.ndarray, np.ndarray]:
        m = self.samples
        c = np.fft.rfft(self.points, axis=0) / m  # (m//2 + 1, 2)
        k = np.arange(len(c))
        w = np.where((k == 0) | ((m % 2 == 0) & (k == m // 2)), 1.0, 2.0)  # one-sided weights
        return c * w[:, None], k

    def shapes(self, tau: np.ndarray | None = None) -> np.ndarray:
        if tau is None:
            return self.points
        c, k = self._coefficients()
        e = np.exp(1j * np.multiply.outer(np.asarray(tau, float), k))  # (..., K)
        return np.real(e @ c)

    def velocity(self, tau: np.ndarray) -> np.ndarray:
        """dr/dtau (..., 2) rad per rad of phase."""
        c, k = self._coefficients()
        e = 1j * k * np.exp(1j * np.multiply.outer(np.asarray(tau, float), k))
        return np.real(e @ c)


def as_path(path: PathLike | np.ndarray) -> PathLike:
    """A path object from a path or an (M, 2) array of samples."""
    if isinstance(path, np.ndarray) or isinstance(path, (list, tuple)):
        return SampledPath(np.asarray(path, float))
    for attr in ("samples", "shapes", "velocity"):
        if not hasattr(path, attr):
            raise ValueError(f"a shape path needs `{attr}` (got {type(path).__name__})")
    return path
