"""Reading bake's 2-D lookup tables (DFG, LTC) as a shader samples them: the one numpy reader,
used by the report, the area-light evaluation and the preview."""

import numpy as np


# Where texel i of an n-texel table axis sits on [0, 1] (read_bilinear's `addressing`):
#   texel_centre  x_i = (i + 0.5) / n   a GPU texture as sampled; bake.products.dfg (texel_centres)
#   node_aligned  x_i = i / (n - 1)     first and last texels on 0 and 1; bake.products.ltc (axes). A
#                                       shader reaches the same texel weights through the published
#                                       uv = x (n - 1) / n + 0.5 / n and texel-centre filtering.
ADDRESSING = ("texel_centre", "node_aligned")


def read_bilinear(table, u, v, addressing="texel_centre"):
    """Bilinear read of a table (rows = v, columns = u, channels last) at the points (u, v) in
    [0, 1] (broadcast against each other), clamp-to-edge, float64: -> broadcast shape + (C,).

    `addressing` (ADDRESSING) says where the texels sit on each axis. Outside the first / last
    texel the edge texel is returned, as a GPU's clamp-to-edge sampler does (a lookup past the
    table's range is how a shader reads it, not an input error)."""
    if addressing not in ADDRESSING:
        raise ValueError(f"addressing {addressing!r} (expected one of {ADDRESSING})")
    t = np.asarray(table, np.float64)
    n_v, n_u = t.shape[:2]

    def taps(x, n):
        x = np.asarray(x, np.float64)
        f = x * n - 0.5 if addressing == "texel_centre" else x * (n - 1)
        f = np.clip(f, 0.0, n - 1.0)
        i0 = np.minimum(np.floor(f).astype(int), n - 1)
        i1 = np.minimum(i0 + 1, n - 1)
        return i0, i1, (f - i0)[..., None]

    u, v = np.broadcast_arrays(np.asarray(u, np.float64), np.asarray(v, np.float64))
    u0, u1, fu = taps(u, n_u)
    v0, v1, fv = taps(v, n_v)
    top = t[v0, u0] * (1 - fu) + t[v0, u1] * fu
    bot = t[v1, u0] * (1 - fu) + t[v1, u1] * fu
    return top * (1 - fv) + bot * fv
