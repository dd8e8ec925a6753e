"""Standard Denavit-Hartenberg chains, vectorised over stations.

One link is ``Rz(theta) Tz(d) Tx(a) Rx(alpha)`` (the standard convention Universal Robots publishes
its parameters in); a chain is the product of its links from the base to the flange. Lengths in m,
angles in rad; the result is ``flange2base`` (the last link's frame in the base frame).
"""

from __future__ import annotations

import numpy as np


def dh_links(theta, d, a, alpha) -> np.ndarray:
    """Link transforms ``(..., 4, 4)`` of joint angles ``theta`` (...) rad and parameters ``d``, ``a``
    (m) and ``alpha`` (rad), all broadcast together."""
    theta, d, a, alpha = np.broadcast_arrays(*(np.asarray(v, dtype=float) for v in (theta, d, a, alpha)))
    ct, st, ca, sa = np.cos(theta), np.sin(theta), np.cos(alpha), np.sin(alpha)
    out = np.zeros(theta.shape + (4, 4))
    out[..., 0, 0], out[..., 0, 1], out[..., 0, 2], out[..., 0, 3] = ct, -st * ca, st * sa, a * ct
    out[..., 1, 0], out[..., 1, 1], out[..., 1, 2], out[..., 1, 3] = st, ct * ca, -ct * sa, a * st
    out[..., 2, 1], out[..., 2, 2], out[..., 2, 3] = sa, ca, d
    out[..., 3, 3] = 1.0
    return out


def dh_chain(q, d, a, alpha) -> np.ndarray:
    """``flange2base`` ``(..., 4, 4)`` of joints ``q`` ``(..., J)`` rad through a chain of J links with
    parameters ``d``, ``a`` (m), ``alpha`` (rad), each ``(J,)`` or ``(..., J)``."""
    links = dh_links(q, d, a, alpha)
    out = links[..., 0, :, :]
    for k in range(1, links.shape[-3]):
        out = out @ links[..., k, :, :]
    return out
