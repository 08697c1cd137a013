"""The plain-text summary of a bifurcation diagram."""

import numpy as np


def bifurcation_summary(diagram) -> str:
    """What exists past the onset, in the order of the diagram."""
    h = diagram.length
    lines = []
    lam_axis = diagram.parameter == "lambda"
    lines.append("critical points of the flat state:" if diagram.critical else
                 "critical points of the flat state: none on this range")
    for p in diagram.critical:
        status = "" if p["converged"] else "  (NOT CONVERGED)"
        label = p["transition"] if p["transition"] == p["kind"] else \
            f"{p['transition']} ({p['kind']})"
        lines.append(f"  {label.replace('_', ' '):>30s}: V = {p['speed']:.8g} m/s, "
                     f"lambda = {p['lambda']:.6g}, f = {p['frequency_hz']:.4f} Hz{status}")
    for hp in diagram.hopf_points:
        verdict = "supercritical" if hp["supercritical"] else "subcritical"
        law = (f", W = K sqrt(lambda - lambda_cr) with K = {hp['amplitude_constant_m']:.4e} m"
               if hp["supercritical"] else "")
        lines.append(f"Hopf point at lambda_cr = {hp['lambda_cr']:.6g}: {verdict} "
                     f"(first Lyapunov coefficient {hp['first_lyapunov_coefficient']:+.4e})"
                     + law)
    cycles = diagram.limit_cycles
    if cycles:
        lines.append(f"limit cycles (exact, shooting; {len(cycles)}):")
        head = "  lambda        V [m/s]      max|w|/h   f [Hz]      stable  max|mult|"
        orders = sorted(diagram.nonlinear_mode)
        if orders:
            head += "  " + "  ".join(f"NM{o} err" for o in orders)
        lines.append(head)
        for c in cycles:
            lam = diagram.lambda_of_speed(c.speed)
            mult = np.asarray(c.floquet_multipliers)
            rest = mult[np.argsort(np.abs(mult - 1.0))][1:]
            amp = float(c.max_deflection)
            row = (f"  {lam:<13.6g} {c.speed:<12.6g} {amp / h:<10.4g} "
                   f"{float(c.frequency) / (2 * np.pi):<11.6g} {'yes' if c.stable else 'no ':<7s}"
                   f" {np.max(np.abs(rest)) if rest.size else float('nan'):<9.6f}")
            if orders:
                errs = []
                for o in orders:
                    pred = float(diagram.manifold.max_deflection(lam, o))
                    errs.append(f"{pred / amp - 1:+9.2%}" if np.isfinite(pred) else "      n/a")
                row += "  " + "  ".join(errs)
            lines.append(row)
        if diagram.nonlinear_mode:
            lines.append("  (NMk err: the nonlinear mode of order k against the exact cycle's "
                         "max |w|)")
    lam_c = diagram.manifold.lambda_cr if diagram.manifold is not None else None
    for name, curves in (("nonlinear mode", diagram.nonlinear_mode),
                         ("seed's graph-style mode", diagram.seed_mode)):
        for order, c in sorted(curves.items()):
            top = float(np.asarray(c["lambda"])[-1])
            to = c["valid_to"]
            where = ("not at the first sample" if to is None else
                     f"up to lambda = {to:.6g} ({to / lam_c:.4g} lambda_cr)"
                     + (", the whole range sampled" if to >= top else ""))
            lines.append(f"{name}, order {order}: error estimate below "
                         f"{diagram.tolerance:.3g} {where}")
    for e in diagram.cycle_events:
        lines.append(f"cycle branch {e['kind'].replace('_', ' ')} at lambda = "
                     f"{e['lambda']:.6g}, multiplier {e['multiplier'][0]:+.4f}"
                     f"{e['multiplier'][1]:+.4f}i")
    for r in diagram.direct_integration:
        x = f"lambda = {r['lambda']:.6g}" if lam_axis else f"V = {r['speed']:.6g} m/s"
        state = "settled" if r["settled"] else "NOT settled"
        lines.append(f"direct integration from the nonlinear mode at {x}: {state} at max|w| = "
                     f"{r['settled_max_deflection_m'] / h:.5g} h after "
                     f"{r['settling_time_s']:.3g} s (exact cycle "
                     f"{r['cycle_max_deflection_m'] / h:.5g} h)")
    for br in diagram.equilibria:
        ok = br.converged
        if np.any(ok):
            lines.append(f"buckled states ({'+-'[br.sign < 0]}) from V_d = "
                         f"{br.divergence_speed:.6g} m/s: max|w| up to "
                         f"{np.nanmax(br.max_deflection[ok]) / h:.4g} h at "
                         f"{br.speeds[ok][-1]:.6g} m/s, "
                         f"{int(np.sum(br.stable & ok))} of {int(ok.sum())} samples stable")
    bb = diagram.backbone
    if bb is not None:
        ok = np.isfinite(bb.frequencies)
        lines.append(f"backbone at V = {bb.speed:.6g} m/s (undamped periodic family of mode "
                     f"{bb.master}): " + ", ".join(
                         f"{a / h:.3g} h: {f / (2 * np.pi):.5g} Hz"
                         for a, f in zip(bb.amplitudes[ok], bb.frequencies[ok])))
    for note in diagram.notes:
        lines.append("note: " + note)
    return "\n".join(lines)
