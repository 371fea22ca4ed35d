"""SE(2), the planar rigid motions: the one place poses and body-frame steps are composed.

An element is (x, y, theta) (any length unit, rad) in arrays of shape (..., 3): a pose in the world,
or a displacement in the body frame it starts from. `compose(a, b)` is a then b (b in the frame a ends
in); `compose_along` nets a run of steps, `compose_track` gives the poses along it, `exp_steps` the
displacement of constant body twists (the exact exponential).
"""

from __future__ import annotations

import numpy as np


def compose(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Products a . b of SE(2) elements (..., 3) (x, y, theta): b expressed in the frame a ends in."""
    a, b = np.asarray(a, float), np.asarray(b, float)
    c, s = np.cos(a[..., 2]), np.sin(a[..., 2])
    return np.stack([a[..., 0] + c * b[..., 0] - s * b[..., 1], a[..., 1] + s * b[..., 0] + c * b[..., 1],
                     a[..., 2] + b[..., 2]], -1)


def inverse(a: np.ndarray) -> np.ndarray:
    """Inverses of SE(2) elements (..., 3): compose(a, inverse(a)) is the identity."""
    a = np.asarray(a, float)
    c, s = np.cos(a[..., 2]), np.sin(a[..., 2])
    return np.stack([-(c * a[..., 0] + s * a[..., 1]), -(-s * a[..., 0] + c * a[..., 1]), -a[..., 2]], -1)


def relative(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Pose b in the frame of pose a (..., 3): inverse(a) . b, the difference taken first (accurate far
    from the origin); theta is b's minus a's, not wrapped."""
    a, b = np.asarray(a, float), np.asarray(b, float)
    c, s = np.cos(a[..., 2]), np.sin(a[..., 2])
    du, dv = b[..., 0] - a[..., 0], b[..., 1] - a[..., 1]
    return np.stack([c * du + s * dv, -s * du + c * dv, b[..., 2] - a[..., 2]], -1)


def wrap(angle):
    """Angles (rad) wrapped to [-pi, pi)."""
    return (np.asarray(angle, float) + np.pi) % (2 * np.pi) - np.pi


def compose_along(steps: np.ndarray, axis: int = -2) -> np.ndarray:
    """Net SE(2) element of a run of body-frame steps along `axis` (steps (..., n, ..., 3))."""
    st = np.moveaxis(steps, axis, -2)
    theta = np.cumsum(st[..., 2], -1) - st[..., 2]  # heading before each step
    c, s = np.cos(theta), np.sin(theta)
    dx = (c * st[..., 0] - s * st[..., 1]).sum(-1)
    dy = (s * st[..., 0] + c * st[..., 1]).sum(-1)
    return np.stack([dx, dy, st[..., 2].sum(-1)], -1)


def compose_labels(table: np.ndarray, labels: np.ndarray) -> np.ndarray:
    """Net SE(2) element (3,) of one cycle: T[labels[j], j] composed in segment order."""
    lab = np.asarray(labels, int)
    return compose_along(table[lab, np.arange(len(lab))], axis=0)


def compose_track(steps: np.ndarray, start: np.ndarray | None = None) -> np.ndarray:
    """World poses (n+1, 3) from body-frame steps (n, 3), starting at `start` (default identity)."""
    start = np.zeros(3) if start is None else np.asarray(start, float)
    theta = start[2] + np.concatenate([[0.0], np.cumsum(steps[:, 2])])
    c, s = np.cos(theta[:-1]), np.sin(theta[:-1])
    dx = c * steps[:, 0] - s * steps[:, 1]
    dy = s * steps[:, 0] + c * steps[:, 1]
    x = start[0] + np.concatenate([[0.0], np.cumsum(dx)])
    y = start[1] + np.concatenate([[0.0], np.cumsum(dy)])
    return np.stack([x, y, theta], -1)


def exp_steps(xi: np.ndarray, dt: np.ndarray) -> np.ndarray:
    """Body-frame displacement (n, 3) of constant twists xi (n, 3) held for dt (n,)."""
    vx, vy, w = xi[:, 0] * dt, xi[:, 1] * dt, xi[:, 2] * dt
    small = np.abs(w) < 1e-9
    ws = np.where(small, 1.0, w)
    s = np.where(small, 1 - w**2 / 6, np.sin(ws) / ws)
    c = np.where(small, w / 2, (1 - np.cos(ws)) / ws)
    return np.stack([s * vx - c * vy, c * vx + s * vy, w], -1)
