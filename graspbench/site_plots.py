"""The site's pictures, each keyed by the content of its inputs, so a rebuild redraws only what changed.

Every picture of `graspbench.site` is drawn from a small JSON-able `inputs` dict (the numbers it plots,
its title, the bytes' digest of a source image) by a `draw_*` function here. Its key is the SHA-256 of
those inputs, the picture kind and `picture_code_version()` (the source of the modules that draw:
this one, `graspbench.viz`, `graspbench.robustness_curve.plot_curves`, and the matplotlib / Pillow
versions). `PictureCache` keeps `pictures.json` in the site folder — {site-relative path: {"key", "sha256"
of the file drawn}} — and draws a picture only when its key differs or the file is not the one drawn
(missing, or overwritten by something else); rebuilding unchanged results draws nothing. Keys cover
content only: no wall-clock figure, no absolute path.
"""

from __future__ import annotations

import hashlib
import inspect
import io
import json
import math
from functools import lru_cache
from pathlib import Path
from typing import Any, Callable

import numpy as np

MANIFEST = "pictures.json"
EXAMPLES_WIDTH = 1400  # px: the example grid (drawn at 1600 px) as a JPEG this wide: captions stay readable
EXAMPLES_QUALITY = 80
# The four per-object charts: (table key, title, kind) — kind "rate" is a share (y from 0 to 1).
BAR_METRICS: tuple[tuple[str, str, str], ...] = (("valid", "Grasp is valid", "rate"),
                                                 ("force_closure", "Average Force Closure", "rate"),
                                                 ("quality", "Quality", "score"),
                                                 ("avpp", "AVPP necessary", "rate"))


@lru_cache(maxsize=1)
def picture_code_version() -> str:
    """SHA-256 (hex, 16 digits) of the code that draws the site's pictures and the libraries' versions."""
    import matplotlib
    import PIL

    from graspbench import robustness_curve, viz

    h = hashlib.sha256()
    for src in (Path(__file__).read_text(), Path(viz.__file__).read_text(), inspect.getsource(robustness_curve.plot_curves),
                f"matplotlib {matplotlib.__version__}", f"Pillow {PIL.__version__}"):
        h.update(src.encode("utf-8"))
        h.update(b"\0")
    return h.hexdigest()[:16]


def picture_key(kind: str, inputs: dict[str, Any]) -> str:
    """SHA-256 (hex) of a picture's kind, its inputs (canonical JSON) and `picture_code_version()`."""
    doc = {"kind": kind, "code": picture_code_version(), "inputs": inputs}
    return hashlib.sha256(json.dumps(doc, sort_keys=True, separators=(",", ":"), allow_nan=True).encode()).hexdigest()


class PictureCache:
    """The site's pictures by key: `picture()` draws into `site/<rel>` unless `pictures.json` holds that
    key for that file and the file's SHA-256 is the one recorded when it was drawn. `drawn` and `reused`
    list the site-relative paths of this build; `save()` writes the manifest of this build's pictures
    (sorted: the same bytes for the same pictures)."""

    def __init__(self, site: Path):
        self.site = Path(site)
        try:
            old = json.loads((self.site / MANIFEST).read_text())
            self.old: dict[str, dict[str, str]] = ({str(k): v for k, v in old.items() if isinstance(v, dict)}
                                                   if isinstance(old, dict) else {})
        except (OSError, ValueError):
            self.old = {}  # no manifest, or a corrupt one: every picture is drawn again
        self.keys: dict[str, dict[str, str]] = {}
        self.drawn: list[str] = []
        self.reused: list[str] = []

    def picture(self, rel: str, kind: str, inputs: dict[str, Any], draw: Callable[[dict[str, Any], Path], Path]) -> Path:
        """The picture `site/<rel>` of `inputs`: reused when its recorded key matches, else `draw(inputs, path)`."""
        path = self.site / rel
        key = picture_key(kind, inputs)
        old = self.old.get(rel, {})
        if old.get("key") == key and path.is_file() and _digest(path) == old.get("sha256"):
            self.reused.append(rel)
        else:
            path.parent.mkdir(parents=True, exist_ok=True)
            draw(inputs, path)
            self.drawn.append(rel)
        self.keys[rel] = {"key": key, "sha256": _digest(path)}
        return path

    def save(self) -> Path:
        from graspbench.io import atomic_write_text

        text = json.dumps(dict(sorted(self.keys.items())), indent=1) + "\n"
        path = self.site / MANIFEST
        if not (path.is_file() and path.read_text() == text):
            atomic_write_text(path, text)
        return path


def _digest(path: Path) -> str:
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()


# ---------------------------------------------------------------------- per-object bar charts
def _num(v: Any) -> float | None:
    return float(v) if isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v) else None


def bars_inputs(table: dict[str, Any], *, title: str, with_paper: bool) -> dict[str, Any]:
    """What the bar charts of a table1.json `table` show: per object with samples, each BAR_METRICS value
    and its 95% CI, the paper's values when `with_paper` (the paper's task and hand), and the title."""
    paper = (table.get("paper") or {}).get("objects", {}) if with_paper else {}
    rows = []
    for r in table["objects"]:
        if not r.get("samples"):
            continue
        row = {"object": r["object"]}
        for key, _t, _k in BAR_METRICS:
            ci = r.get(f"{key}_ci") or [None, None]
            row[key] = [_num(r.get(key)), _num(ci[0]), _num(ci[1])]
            if key in paper.get(r["object"], {}):
                row[f"paper_{key}"] = _num(paper[r["object"]][key])
        rows.append(row)
    return {"rows": rows, "title": title, "with_paper": bool(with_paper)}


def draw_bars(inputs: dict[str, Any], out: Path) -> Path:
    """Per-object bar charts (BAR_METRICS) with 95% CIs and, where given, the paper's values (diamonds);
    the legend sits above the charts, outside the data."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from graspbench.viz import method_colour, save_figure

    rows = inputs["rows"]
    names = [r["object"] for r in rows]
    fig, axes = plt.subplots(2, 2, figsize=(12.0, 6.8), sharex=True)
    x = np.arange(len(names))
    handles = {}
    for ax, (key, title, kind) in zip(axes.ravel(), BAR_METRICS):
        y = np.array([r[key][0] or 0.0 for r in rows], dtype=float)
        lo = np.array([r[key][1] if r[key][1] is not None else y[j] for j, r in enumerate(rows)], dtype=float)
        hi = np.array([r[key][2] if r[key][2] is not None else y[j] for j, r in enumerate(rows)], dtype=float)
        err = np.vstack([np.clip(y - lo, 0, None), np.clip(hi - y, 0, None)]) if rows else None
        handles["ours (95% CI)"] = ax.bar(x, y, color="#4c8cbf", yerr=err, capsize=2, error_kw={"elinewidth": 0.8})
        px = [i for i, r in enumerate(rows) if r.get(f"paper_{key}") is not None]
        if px:
            (handles["paper (Schmidt et al. 2018)"],) = ax.plot(px, [rows[i][f"paper_{key}"] for i in px], "D",
                                                                color=method_colour("paper"), markersize=4)
        ax.set_title(title, fontsize=10)
        ax.grid(axis="y", alpha=0.3)
        if kind == "rate":
            ax.set_ylim(0, 1.05)
    for ax in axes[1]:
        ax.set_xticks(x, names, rotation=60, ha="right", fontsize=8)
    fig.suptitle(inputs["title"], fontsize=10)
    fig.tight_layout(rect=(0, 0, 1, 0.95))
    fig.legend(list(handles.values()), list(handles), loc="upper right", ncol=len(handles), fontsize=8, frameon=False,
               bbox_to_anchor=(0.995, 0.995))
    return save_figure(fig, out, dpi=80)


# ---------------------------------------------------------------------- example grid
def examples_inputs(src: Path) -> dict[str, Any]:
    """The example grid's source image by content (SHA-256 of examples.png) and the output's size."""
    return {"sha256": hashlib.sha256(Path(src).read_bytes()).hexdigest(), "width": EXAMPLES_WIDTH,
            "quality": EXAMPLES_QUALITY}


def draw_examples(src: Path) -> Callable[[dict[str, Any], Path], Path]:
    """A drawer for `PictureCache.picture`: examples.png `src` as a JPEG at most `inputs["width"]` px wide."""

    def draw(inputs: dict[str, Any], out: Path) -> Path:
        from PIL import Image

        from graspbench.io import atomic_write_bytes

        with Image.open(src) as im:
            im = im.convert("RGB")
            w = int(inputs["width"])
            if im.width > w:
                im = im.resize((w, round(im.height * w / im.width)), Image.LANCZOS)
            buf = io.BytesIO()
            im.save(buf, format="JPEG", quality=int(inputs["quality"]), optimize=True)
        return atomic_write_bytes(out, buf.getvalue())

    return draw


# ---------------------------------------------------------------------- robustness curves
def curves_inputs(curves: list[dict[str, Any]], *, title: str) -> dict[str, Any]:
    """The curves (robustness_curve.json documents, in order) and the title."""
    return {"curves": curves, "title": title}


def draw_curves(inputs: dict[str, Any], out: Path) -> Path:
    from graspbench.robustness_curve import plot_curves

    return plot_curves(inputs["curves"], out, title=inputs["title"])


# ---------------------------------------------------------------------- ROC curves of the hold test
def roc_inputs(agreement: dict[str, Any], *, title: str) -> dict[str, Any] | None:
    """What the ROC picture of a run's agreement.json shows: per analytic score its label, AUC and curve
    points (FPR, TPR), and the title; None when no score holds curve points (an agreement.json written
    before they were recorded, or no grasp hold-tested)."""
    curves = []
    for r in agreement.get("predictors") or []:
        roc = r.get("roc") if isinstance(r, dict) else None
        if not isinstance(roc, dict) or not roc.get("fpr") or len(roc.get("fpr", [])) != len(roc.get("tpr", [])):
            continue
        curves.append({"predictor": str(r.get("predictor")), "label": str(r.get("label") or r.get("predictor")),
                       "auc": _num(r.get("auc")), "fpr": [float(v) for v in roc["fpr"]],
                       "tpr": [float(v) for v in roc["tpr"]]})
    if not curves:
        return None
    return {"curves": curves, "title": title, "used": agreement.get("used"), "held": agreement.get("held")}


def draw_roc(inputs: dict[str, Any], out: Path) -> Path:
    """Each analytic score's ROC curve against the hold test on one set of axes, the chance diagonal
    dashed, the AUC in the legend (beside the axes, outside the data; the picture cropped to fit it)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from graspbench.viz import PALETTE, save_figure

    fig, ax = plt.subplots(figsize=(8.6, 4.6))
    ax.plot([0, 1], [0, 1], "--", color="#9aa7b1", linewidth=1, label="chance (AUC 0.5)")
    styles = ("-", "-", "--", "-.", ":", "-")
    for i, c in enumerate(inputs["curves"]):
        auc = "–" if c["auc"] is None else f"{c['auc']:.3f}"
        # earlier curves wider: a curve that coincides with a later one (the same decisions) stays visible
        ax.plot(c["fpr"], c["tpr"], styles[i % len(styles)], color=PALETTE[i % len(PALETTE)],
                linewidth=max(3.4 - 0.45 * i, 1.0), label=f"{c['label']} (AUC {auc})")
    ax.set_xlim(-0.01, 1.01)
    ax.set_ylim(-0.01, 1.01)
    ax.set_aspect("equal")
    ax.set_xlabel("false-positive rate (dropped grasps predicted to hold)", fontsize=9)
    ax.set_ylabel("true-positive rate (held grasps predicted)", fontsize=9)
    ax.grid(alpha=0.3)
    sub = (f"{inputs['used']} hold-tested grasps, {inputs['held']} held" if inputs.get("used") is not None else "")
    ax.set_title(inputs["title"] + (f"\n{sub}" if sub else ""), fontsize=9)
    ax.legend(loc="center left", bbox_to_anchor=(1.02, 0.5), fontsize=8, frameon=False)
    return save_figure(fig, out, dpi=100, bbox_inches="tight")  # the legend beside the axes is inside the picture
