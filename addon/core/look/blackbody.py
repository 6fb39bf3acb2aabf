"""The colour of a blackbody at a temperature, as Cycles computes it (Principled Volume's blackbody).

Cycles fits the Rec. 709 colour of a blackbody between 800 K and 12000 K piecewise: ``a / T + b T + c``
for red and green, a cubic in T for blue, seven pieces (``svm_math_blackbody_color_rec709`` in
``intern/cycles/kernel/svm/math_util.h``, coefficients in ``kernel/tables.h``).  Above 12000 K the
colour is constant; below 800 K it is a fixed colour with small negative channels, which Cycles does
not clamp, so neither does Volray.  The kernels get the same pieces (``m_blackbody`` in
``kernels/material.h``), generated from these tables by :func:`cl_tables`.
"""

from __future__ import annotations

import numpy as np

#: Stefan-Boltzmann constant as Cycles writes it (W m^-2 K^-4).
STEFAN_BOLTZMANN = 5.670373e-8
#: Cycles' blackbody intensity per T^4: sigma * 1e-6 / pi.
INTENSITY_SCALE = STEFAN_BOLTZMANN * 1e-6 / np.pi

#: Lower bounds of the seven pieces (K).
BREAKS = (965.0, 1167.0, 1449.0, 1902.0, 3315.0, 6365.0)
HOT = (0.8262954810464208, 0.9945080501520986, 1.566307710274283)      # t >= 12000 K
COLD = (5.413294490189271, -0.20319390035873933, -0.0822535242887164)  # t < 800 K
TABLE_R = ((1.61919106e+03, -2.05010916e-03, 5.02995757e+00), (2.48845471e+03, -1.11330907e-03, 3.22621544e+00),
           (3.34143193e+03, -4.86551192e-04, 1.76486769e+00), (4.09461742e+03, -1.27446582e-04, 7.25731635e-01),
           (4.67028036e+03, 2.91258199e-05, 1.26703442e-01), (4.59509185e+03, 2.87495649e-05, 1.50345020e-01),
           (3.78717450e+03, 9.35907826e-06, 3.99075871e-01))
TABLE_G = ((-4.88999748e+02, 6.04330754e-04, -7.55807526e-02), (-7.55994277e+02, 3.16730098e-04, 4.78306139e-01),
           (-1.02363977e+03, 1.20223470e-04, 9.36662319e-01), (-1.26571316e+03, 4.87340896e-06, 1.27054498e+00),
           (-1.42529332e+03, -4.01150431e-05, 1.43972784e+00), (-1.17554822e+03, -2.16378048e-05, 1.30408023e+00),
           (-5.00799571e+02, -4.59832026e-06, 1.09098763e+00))
TABLE_B = ((5.96945309e-11, -4.85742887e-08, -9.70622247e-05, -4.07936148e-03),
           (2.40430366e-11, 5.55021075e-08, -1.98503712e-04, 2.89312858e-02),
           (-1.40949732e-11, 1.89878968e-07, -3.56632824e-04, 9.10767778e-02),
           (-3.61460868e-11, 2.84822009e-07, -4.93211319e-04, 1.56723440e-01),
           (-1.97075738e-11, 1.75359352e-07, -2.50542825e-04, -2.22783266e-02),
           (-1.61997957e-13, -1.64216008e-08, 3.86216271e-04, -7.38077418e-01),
           (6.72650283e-13, -2.73078809e-08, 4.24098264e-04, -7.52335691e-01))


def blackbody_rgb(temperature) -> np.ndarray:
    """Cycles' Rec. 709 blackbody colour of each temperature (K): shape ``T.shape + (3,)``."""
    t = np.asarray(temperature, dtype=np.float64)
    piece = np.searchsorted(np.asarray(BREAKS), t, side="right")
    safe = np.where(t > 0, t, 1.0)
    r, g, b = (np.asarray(x, dtype=np.float64)[piece] for x in (TABLE_R, TABLE_G, TABLE_B))
    rgb = np.stack([r[..., 0] / safe + r[..., 1] * t + r[..., 2],
                    g[..., 0] / safe + g[..., 1] * t + g[..., 2],
                    ((b[..., 0] * t + b[..., 1]) * t + b[..., 2]) * t + b[..., 3]], axis=-1)
    rgb = np.where((t >= 12000.0)[..., None], np.asarray(HOT), rgb)
    return np.where((t < 800.0)[..., None], np.asarray(COLD), rgb)


def blackbody_bounds(lo, hi) -> tuple[np.ndarray, np.ndarray]:
    """Per-channel bounds of :func:`blackbody_rgb` over temperatures in ``[lo, hi]`` (arrays): from the
    colour at the ends and at a dense grid of temperatures between, widened by a little; the pieces are
    smooth, so the grid's spacing bounds what it can miss."""
    lo, hi = np.asarray(lo, dtype=np.float64), np.asarray(hi, dtype=np.float64)
    probe = np.concatenate([np.geomspace(100.0, 20000.0, 400), np.asarray(BREAKS), [800.0, 12000.0]])
    inside = (probe[None, :] >= lo[:, None]) & (probe[None, :] <= hi[:, None])
    colours = blackbody_rgb(probe)                                   # (P, 3)
    ends = np.stack([blackbody_rgb(lo), blackbody_rgb(hi)])           # (2, N, 3)
    big = np.where(inside[..., None], colours[None], np.nan)          # (N, P, 3)
    with np.errstate(all="ignore"):
        low = np.fmin(np.nanmin(np.concatenate([big, ends.transpose(1, 0, 2)], axis=1), axis=1), ends.min(0))
        high = np.fmax(np.nanmax(np.concatenate([big, ends.transpose(1, 0, 2)], axis=1), axis=1), ends.max(0))
    pad = 0.02 * (np.abs(low) + np.abs(high)) + 1e-6
    return low - pad, high + pad


def cl_tables() -> str:
    """The tables and pieces as OpenCL C constants for ``kernels/material.h``'s ``m_blackbody``."""
    def rows(table):
        return ", ".join("{" + ", ".join(f"{v!r}f" for v in row) + "}" for row in table)

    return (f"__constant float BB_BREAKS[6] = {{{', '.join(f'{v!r}f' for v in BREAKS)}}};\n"
            f"__constant float BB_R[7][3] = {{{rows(TABLE_R)}}};\n"
            f"__constant float BB_G[7][3] = {{{rows(TABLE_G)}}};\n"
            f"__constant float BB_B[7][4] = {{{rows(TABLE_B)}}};\n"
            f"__constant float BB_HOT[3] = {{{', '.join(f'{v!r}f' for v in HOT)}}};\n"
            f"__constant float BB_COLD[3] = {{{', '.join(f'{v!r}f' for v in COLD)}}};\n")
