"""Figures of the report (matplotlib, Agg backend): error versus time per product with the
Pareto front, and image panels (reference, baked, error heat map). Each returns PNG bytes."""

import io

import numpy as np

from bake.envmap import LUMA, REC709


def _plt():
    import matplotlib

    matplotlib.use("Agg", force=True)
    import matplotlib.pyplot as plt

    return plt


def _png(fig):
    buf = io.BytesIO()
    # no timestamps in the file: the same figure gives the same bytes
    fig.savefig(buf, format="png", dpi=100, metadata={"Software": None})
    _plt().close(fig)
    return buf.getvalue()


def _family(s):
    return s.get("family") or s["product"]


def error_vs_time(record, title, xlabel="seconds (best of N)", lines=None, chosen=None):
    """`lines`: a params key; each family's points joined in its order. `chosen`: a family drawn
    bold (thick line, star markers) and named so in the legend."""
    plt = _plt()
    fig, ax = plt.subplots(figsize=(7.5, 5))
    pts = [s for s in record["settings"] if s["error"]["value"] > 0 and s["seconds"] > 0]
    fams = sorted({_family(s) for s in pts})
    for f in fams:
        sub = [s for s in pts if _family(s) == f]
        if lines:
            sub = sorted(sub, key=lambda s: s["params"][lines])
        big = f == chosen
        sc = ax.scatter([s["seconds"] for s in sub], [s["error"]["value"] for s in sub], s=90 if big else 28,
                        marker="*" if big else "o", zorder=3 if big else 2, label=f + (" (chosen)" if big else ""))
        if lines:
            ax.plot([s["seconds"] for s in sub], [s["error"]["value"] for s in sub], color=sc.get_facecolor()[0],
                    lw=2.4 if big else 0.8, alpha=0.9 if big else 0.6)
    front = sorted((s for s in pts if s.get("pareto")), key=lambda s: s["seconds"])
    if front:
        ax.step([s["seconds"] for s in front], [s["error"]["value"] for s in front], where="post", color="k",
                lw=1.2, label="Pareto front")
        ax.scatter([s["seconds"] for s in front], [s["error"]["value"] for s in front], facecolors="none",
                   edgecolors="k", s=90)
    for s in front:
        if not s.get("preset"):
            ax.annotate(s["id"], (s["seconds"], s["error"]["value"]), textcoords="offset points", xytext=(5, -9),
                        fontsize=6, color="0.3")
    for s in pts:
        if s.get("preset"):
            ax.annotate(s["preset"], (s["seconds"], s["error"]["value"]), textcoords="offset points", xytext=(6, 6),
                        fontsize=9, weight="bold")
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xlabel(xlabel)
    ax.set_ylabel(record["error_metric"][:60] + ("..." if len(record["error_metric"]) > 60 else ""), fontsize=8)
    ax.set_title(title, fontsize=10)
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=7, ncol=2)
    fig.tight_layout()
    return _png(fig)


def _display(img, scale):
    x = np.maximum(np.asarray(img, np.float64), 0.0) / scale
    return np.clip((x / (1.0 + x)) ** (1 / 2.2), 0.0, 1.0)


def panels(rows, title):
    """rows: [(label, reference (H, W, 3), baked (H, W, 3))] -> reference | baked | error heat map
    (|baked - reference| luminance relative to the reference's mean luminance)."""
    plt = _plt()
    fig, axes = plt.subplots(len(rows), 3, figsize=(11, 2.6 * len(rows) + 0.6), squeeze=False)
    for (label, ref, baked), ax in zip(rows, axes):
        ref = np.asarray(ref, np.float64)
        baked = np.asarray(baked, np.float64)
        mean = max(float((ref @ LUMA[REC709]).mean()), 1e-30)
        err = np.abs((baked - ref) @ LUMA[REC709]) / mean
        ax[0].imshow(_display(ref, mean))
        ax[0].set_title("reference", fontsize=9)
        ax[1].imshow(_display(baked, mean))
        ax[1].set_title(label, fontsize=9)
        im = ax[2].imshow(err, cmap="inferno", vmin=0.0, vmax=max(float(err.max()), 1e-12))
        ax[2].set_title(f"|error| / mean luminance (max {err.max():.2e})", fontsize=9)
        fig.colorbar(im, ax=ax[2], fraction=0.046)
        for a in ax:
            a.set_axis_off()
    fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    return _png(fig)
