"""PNG plots of the benchmark (matplotlib with the Agg backend: no display needed).

matplotlib lives in ``.venv-bench`` only; it is imported when a plot is drawn,
so this module imports anywhere (the core's import test walks every module)
and :func:`write_plots` raises ImportError without matplotlib, which the
report turns into a note.
"""

from __future__ import annotations

from pathlib import Path

_MARKERS = {"BVR": "o", "ERT": "s", "ESS": "^", "TVS": "v", "RBDV": "D", "FAST": "*", "AUTO": "P"}


def _caption(fig, host: dict, device: dict | None) -> None:
    name = (device or {}).get("name", "?")
    fig.text(0.01, 0.005, f"{host.get('cpu')}, {host.get('cores')} cores; {name}; {host.get('date')}", fontsize=6,
             color="0.4")


def sweep_plot(out: Path, sw: dict) -> list[str]:
    """Per volume: RMSE against parallel seconds, log-log, the Pareto front joined."""
    paths = []
    for v in sw["volumes"]:
        fig, ax = plt.subplots(figsize=(6.4, 4.6))
        pts = v["points"]
        for variant in dict.fromkeys(p["variant"] for p in pts):
            mine = [p for p in pts if p["variant"] == variant]
            steps = [p for p in mine if p["ert_threshold"] == 0.98]
            ax.loglog([p["parallel_s"] for p in steps], [max(p["rmse"], 1e-9) for p in steps],
                      marker=_MARKERS.get(variant, "o"), linestyle=":",
                      label=f"{variant} (step {steps[0]['step']:g} .. {steps[-1]['step']:g})")
            ths = [p for p in mine if p["ert_threshold"] != 0.98]
            if ths:
                ax.loglog([p["parallel_s"] for p in ths], [max(p["rmse"], 1e-9) for p in ths],
                          marker=_MARKERS.get(variant, "o"), linestyle="none", fillstyle="none",
                          label=f"{variant} (threshold {min(p['ert_threshold'] for p in ths):g} .. "
                                f"{max(p['ert_threshold'] for p in ths):g}, step {ths[0]['step']:g})")
        front = [pts[i] for i in v["pareto"]]
        ax.loglog([p["parallel_s"] for p in front], [max(p["rmse"], 1e-9) for p in front], color="k", linewidth=1.5,
                  label="Pareto front")
        ax.set_xlabel("parallel kernel seconds")
        ax.set_ylabel(f"RMSE vs float64 reference (step {v['reference_step']})")
        ax.set_title(f"Error against run time: {v['volume']}, {v['size'][0]}x{v['size'][1]}")
        ax.grid(True, which="both", alpha=0.3)
        ax.legend(fontsize=6, ncol=2)
        _caption(fig, sw["host"], sw.get("device"))
        path = out / f"sweep_{v['volume']}.png"
        fig.savefig(path, dpi=110, bbox_inches="tight")
        plt.close(fig)
        paths.append(str(path))
    return paths


def scaling_plot(out: Path, sc: dict) -> str:
    """Time against volume edge, image pixels and ESS occupancy, side by side."""
    fig, axes = plt.subplots(1, 3, figsize=(13, 4))
    for key, ax, x, label in (("volume_size", axes[0], "n", "volume edge n (n^3 voxels)"),
                              ("image_size", axes[1], "pixels", "image pixels")):
        pts = sc[key]["points"]
        for variant in dict.fromkeys(p["variant"] for p in pts):
            mine = [p for p in pts if p["variant"] == variant]
            xs, ys = [p[x] for p in mine], [p["parallel_s"] for p in mine]
            ax.loglog(xs, ys, marker=_MARKERS.get(variant, "o"), label=variant)
            if len(xs) > 1:  # the linear trend from the first point, for the eye
                ax.loglog(xs, [ys[0] * xi / xs[0] for xi in xs], color="0.6", linestyle="--", linewidth=0.8)
        ax.set_xlabel(label)
        ax.set_ylabel("parallel kernel seconds")
        ax.grid(True, which="both", alpha=0.3)
        ax.legend(fontsize=7, title="dashed: linear", title_fontsize=7)
    pts = sc["occupancy"]["points"]
    for variant in dict.fromkeys(p["variant"] for p in pts):
        mine = sorted((p for p in pts if p["variant"] == variant), key=lambda p: p["occupancy"] or 0)
        axes[2].plot([p["occupancy"] for p in mine], [p["parallel_s"] for p in mine], marker=_MARKERS.get(variant, "o"),
                     label=variant)
    axes[2].set_xlabel("occupancy (visible bricks / all bricks)")
    axes[2].set_ylabel("parallel kernel seconds")
    axes[2].grid(True, alpha=0.3)
    axes[2].legend(fontsize=7)
    fig.suptitle(f"Scaling: {sc['volume_size']['volume']} at n^3; {sc['image_size']['volume']} at 128^2..1024^2 "
                 "and under a moving opacity onset")
    _caption(fig, sc["host"], sc.get("device"))
    path = out / "scaling.png"
    fig.savefig(path, dpi=110, bbox_inches="tight")
    plt.close(fig)
    return str(path)


def table1_plot(out: Path, t1: dict) -> str:
    """Parallel seconds per variant and volume (bars), and speedup against EVIC (lines)."""
    fig, (a, b) = plt.subplots(1, 2, figsize=(12, 4.2))
    vols = [v["name"] for v in t1["volumes"]]
    variants = list(dict.fromkeys(r["variant"] for r in t1["runs"]))
    runs = {(r["volume"], r["variant"]): r for r in t1["runs"]}
    width = 0.8 / max(1, len(variants))
    for j, variant in enumerate(variants):
        a.bar([i + j * width for i in range(len(vols))], [runs.get((v, variant), {}).get("parallel_s") or 0 for v in vols],
              width, label=variant)
    a.set_xticks([i + 0.4 - width / 2 for i in range(len(vols))], vols, fontsize=7, rotation=15)
    a.set_yscale("log")
    a.set_ylabel("parallel kernel seconds")
    a.legend(fontsize=6, ncol=4)
    evic = {v["name"]: v["evic"] for v in t1["volumes"]}
    order = sorted(vols, key=evic.get)
    for variant in variants:
        b.plot([evic[v] for v in order], [runs.get((v, variant), {}).get("speedup") or float("nan") for v in order],
               marker=_MARKERS.get(variant, "o"), label=variant)
    b.set_xlabel("EVIC")
    b.set_ylabel("speedup (sequential / parallel)")
    b.grid(True, alpha=0.3)
    b.legend(fontsize=6, ncol=4)
    s = t1["settings"]
    fig.suptitle(f"Table 1 at {s['width']}x{s['height']}, step {s['step']}: PoCL on the CPU, not a GPU")
    _caption(fig, t1["host"], t1["devices"]["parallel"])
    path = out / "table1.png"
    fig.savefig(path, dpi=110, bbox_inches="tight")
    plt.close(fig)
    return str(path)


def limit_plot(out: Path, li: dict) -> str:
    """Each variant's fraction of the trilinear limit, per sample taken and per read."""
    rows = [f for v in li["volumes"] for f in v["fractions"]]
    fig, ax = plt.subplots(figsize=(10, 4))
    labels = [f"{f['volume']}\n{f['variant']}" for f in rows]
    xs = range(len(rows))
    ax.bar([x - 0.2 for x in xs], [f["fraction_per_sample"] for f in rows], 0.4, label="per sample taken")
    ax.bar([x + 0.2 for x in xs], [f["fraction_per_read"] for f in rows], 0.4, label="per trilinear read")
    ax.axhline(0.5, color="r", linewidth=1, linestyle="--", label="target 0.5")
    ax.set_xticks(list(xs), labels, fontsize=5)
    ax.set_ylabel("fraction of sample_only.cl's samples/s")
    ax.legend(fontsize=7)
    _caption(fig, li["host"], li["devices"]["parallel"])
    path = out / "limit.png"
    fig.savefig(path, dpi=110, bbox_inches="tight")
    plt.close(fig)
    return str(path)


def _pyplot():
    import matplotlib

    matplotlib.use("Agg")  # before pyplot: headless, file output only
    from matplotlib import pyplot

    return pyplot


plt = None  # matplotlib.pyplot once write_plots() has imported it


def write_plots(out: Path, d: dict) -> list[str]:
    """Every plot the parts present in ``d`` allow; their paths."""
    global plt
    plt = _pyplot()
    paths = []
    if "table1" in d:
        paths.append(table1_plot(out, d["table1"]))
    if "sweep" in d:
        paths += sweep_plot(out, d["sweep"])
    if "scaling" in d:
        paths.append(scaling_plot(out, d["scaling"]))
    if "limit" in d:
        paths.append(limit_plot(out, d["limit"]))
    return paths
