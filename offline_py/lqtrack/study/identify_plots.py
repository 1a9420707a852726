"""The identification figure: the validation experiment, measured against the model's output,
and the residual."""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

import numpy as np

from lqtrack.report.plots import plt, save


def identify_figure(path: str | os.PathLike[str], ident: Any, *, unit: str = "rad") -> Path:
    val = ident.validation
    t = np.arange(len(val.y)) * val.T
    fig, (a1, a2, a3) = plt.subplots(3, 1, figsize=(9.0, 7.0), sharex=True,
                                     gridspec_kw={"height_ratios": [3, 2, 2]})
    a1.plot(t, val.y, lw=0.8, label="measured y (validation)")
    a1.plot(t, ident.validation_yhat, lw=0.8, ls="--", label="identified model")
    a1.set_ylabel(unit)
    a1.legend(fontsize=8)
    f = ident.fit
    a1.set_title("identified " + ", ".join(f"{k} = {f.estimate[k]:.4g} ± {f.stderr[k]:.2g}"
                                           for k in f.estimate)
                 + f"; validation fit {ident.validation_fit_percent:.1f} %", fontsize=9)
    a2.plot(t, 1e3 * (val.y - ident.validation_yhat), lw=0.6, color="C3")
    a2.set_ylabel(f"residual [m{unit}]")
    a3.plot(t, val.v, lw=0.6, color="C2")
    a3.set_ylabel("valve signal")
    a3.set_xlabel("t [s]")
    for a in (a1, a2, a3):
        a.grid(alpha=0.3)
    fig.tight_layout()
    return save(fig, path)


def lti_figure(path: str | os.PathLike[str], f: Any, val: Any, *, unit: str = "rad") -> Path:
    """The lti fit: the validation run against the model's output, the residual, and the
    singular values that chose the order."""
    t = np.arange(len(val.y)) * val.T
    yhat = f.plant.simulate(val.v)[:, 0]
    fig = plt.figure(figsize=(10.0, 6.5))
    g = fig.add_gridspec(2, 2, width_ratios=[3, 1])
    a1 = fig.add_subplot(g[0, 0])
    a2 = fig.add_subplot(g[1, 0], sharex=a1)
    a3 = fig.add_subplot(g[:, 1])
    a1.plot(t, val.y, lw=0.8, label="measured y (validation)")
    a1.plot(t, yhat, lw=0.8, ls="--", label=f"identified order-{f.order} model")
    a1.set_ylabel(unit)
    a1.legend(fontsize=8)
    a1.set_title(f"subspace (PO-MOESP) fit; validation {f.validation_fit_percent:.1f} %",
                 fontsize=9)
    a2.plot(t, 1e3 * (val.y - yhat), lw=0.6, color="C3")
    a2.set_ylabel(f"residual [m{unit}]")
    a2.set_xlabel("t [s]")
    sv = f.singular_values[:12]
    k = np.arange(1, len(sv) + 1)
    a3.semilogy(k, sv, "o-", ms=4)
    a3.semilogy([f.order], [sv[f.order - 1]], "s", ms=9, mfc="none", color="C3",
                label=f"order {f.order}")
    a3.set_xticks(k)
    a3.set_xlabel("index")
    a3.set_title("singular values", fontsize=9)
    a3.legend(fontsize=8)
    for a in (a1, a2, a3):
        a.grid(alpha=0.3, which="both")
    fig.tight_layout()
    return save(fig, path)
