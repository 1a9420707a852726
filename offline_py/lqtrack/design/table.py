"""The specification table `lqtrack design` prints: per corner the predicted deviation against
the tolerance, per limit and axis the predicted peak against the limit, then the chosen
bandwidth and the cycle time against the original."""

from __future__ import annotations

from lqtrack.design.search import Design, _fmt_b


def format_spec(d: Design) -> str:
    """Every designed run's table (a multi-run job: one after the other)."""
    return "\n\n".join(_one(x) for x in (d.runs or [d]))


def _one(d: Design) -> str:
    run = any("achieved" in r for r in d.rows)
    head = (f"{'requirement':<28} {'t [s]':>9} {'predicted':>12} {'limit':>12} {'use':>7}"
            + (f" {'compiled':>12}" if run else "") + "  unit")
    lines = [f"{d.job.name}/{d.spec.run.name}: design to specification", head, "-" * len(head)]
    for row in d.rows:
        lim = row.get("held", row["limit"])
        use = 100.0 * row["predicted"] / lim if lim else float("nan")
        shown = f"{row['limit']:.4g}" + ("*" if "held" in row else "")
        got = (f" {row['achieved']:>12.5g}" if "achieved" in row else " " * 13) if run else ""
        lines.append(f"{row['what']:<28} {row['t']:>9.3f} {row['predicted']:>12.5g} "
                     f"{shown:>12} {use:>6.1f}%{got}  {row['unit']}")
    if any("held" in r for r in d.rows):
        lines.append(f"* held to {100 * (1 - d.spec.margin):g} % of the limit (margin "
                     f"{100 * d.spec.margin:g} %); use is against the held value")
    if d.achieved is not None:
        lines.append(f"compiled run: worst deviation {d.achieved:.5g} {d.job.unit} "
                     f"({100 * d.achieved / d.spec.tolerance:.1f} % of the tolerance), peak |u| "
                     f"{d.achieved_u:.4g} {d.job.u_unit}")
    fam = d.spec.family
    for w in d.q_windows:
        lines.append(f"Q(t) window: Q x {w[2]:.4g} on [{w[0]:.3f}, {w[1]:.3f}] s, ramps "
                     f"{w[3]:.3g} s")
    lines.append(f"bandwidth: {_fmt_b(fam, d.prediction.b)} (stable up to "
                 f"{_fmt_b(fam, d.bound)}); timing = {d.spec.timing!r}")
    c = d.constrained
    if c is not None:
        lines.append(f"limits = 'constrained': |u| <= {', '.join(f'{v:.4g}' for v in c.u_max)} "
                     f"{d.job.u_unit} on every sample ({c.active} of {c.u.shape[0]} at the "
                     f"limit), cost {c.cost.sum():.6g} against {c.cost_free.sum():.6g} "
                     f"unconstrained; OSQP {c.solve_time:.3g} s in {c.windows} "
                     f"window{'s' if c.windows != 1 else ''}")
        worst = float(d.prediction.dev.max())
        if worst > d.spec.tolerance:
            lines.append(f"the tolerance is not met where the limit binds (worst "
                         f"{worst:.5g} {d.job.unit}): the timing is kept; limits = "
                         "'time_scaling' slows the reference instead")
    slow = (f", {len(d.windows)} slowed stretch{'es' if len(d.windows) != 1 else ''}"
            if d.windows else ", not slowed" if c is None else ", timing kept")
    lines.append(f"cycle time: {d.cycle:.4g} s (as given {d.cycle0:.4g} s, "
                 f"+{100 * (d.cycle / d.cycle0 - 1) if d.cycle0 else 0.0:.1f} %){slow}")
    return "\n".join(lines)
