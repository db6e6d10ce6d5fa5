"""The report's sections drawn from the evidence of :mod:`drivesynth.verify.evidence`: the worst cases
replayed (their traces and backlash crossings) and H_m against H_M.

:func:`worst_block` is the unit of work a process pool runs: a function of explicit, picklable arguments
that asks verify to replay a case and returns its HTML (the figure as a spec the page draws).
:func:`hm_section` draws the comparison :func:`~drivesynth.verify.evidence.model_agreement` returned.
"""

from __future__ import annotations

import math

from drivesynth.report.figures import comparison_figure, trace_figure
from drivesynth.report.markup import anchor, esc, figure, fmt, num
from drivesynth.verify.evidence import case_evidence
from drivesynth.verify.run import campaign_ref

__all__ = ["hm_section", "section_worst", "worst_block"]


def section_worst(camp, futures) -> tuple[str, str, dict]:
    """Sections 4 and 5: the worst cases' traces and their backlash crossings.

    Parameters
    ----------
    camp : Campaign or None
        The campaign the worst cases were replayed from (None: not found, nothing replayed).
    futures : sequence
        The results (objects with ``.result()``) of :func:`worst_block` per worst case, in the order of
        :func:`~drivesynth.verify.evidence.worst_cases`.

    Returns
    -------
    (str, str, dict)
        The HTML of section 4 and of section 5, and case id -> energy balance (J) of each worst case.
    """
    out = ['<h2 id="worst">4. Worst cases: time traces</h2>',
           '<p class="explain">Every case that is the worst case of some requirement, re-simulated from its '
           "seed and parameters (the same run as in the campaign). Panels: vehicle acceleration (raw and "
           "10 Hz low-passed), the jerk (its derivative, the felt \"kick\"), engine and wheel speed, the "
           "semi-axle shaft torque with the engine torque, the clutch state and the backlash state (Free = "
           "the gear teeth are in the gap, no torque is transmitted; each Free -> Coupled transition is an "
           "impact). Point at a figure to read every channel at that time.</p>"]
    bl = ['<h2 id="backlash">5. Backlash crossings of the worst cases</h2>',
          '<p class="explain">A <i>crossing</i> is a traversal of the backlash gap from one flank to the '
          "other; its impact speed (relative speed at contact) makes the clunk. The requirement is at most "
          "one crossing per torque reversal, none back against the torque.</p>",
          "<table><tr><th>case</th><th>crossing</th><th>direction</th><th>leave [s]</th><th>contact [s]</th>"
          "<th>time in gap [s]</th><th>impact speed [rad/s]</th><th>torque reversal</th><th>against torque</th></tr>"]
    energy = {}
    if camp is None:
        out.append("<p>The campaign file was not found, so the worst cases could not be replayed.</p>")
        bl.append("</table>")
        return "\n".join(out), "\n".join(bl), energy
    for o, b, (cid, e) in [f.result() for f in futures]:
        out.extend(o)
        bl.extend(b)
        energy[cid] = e
    bl.append("</table>")
    return "\n".join(out), "\n".join(bl), energy


def _params_text(params: dict) -> str:
    """The drawn parameters as ``key = value`` (lists in brackets), or "nominal"."""
    return ", ".join(f"{k} = {fmt(v, 5) if not isinstance(v, list) else '[' + ', '.join(fmt(x, 3) for x in v) + ']'}"
                     for k, v in params.items()) or "nominal"


def _figures_text(r: dict) -> str:
    """The line of a worst case's main indices: a pedal step's, or a shift's or launch's."""
    if math.isnan(num(r.get("man_t0"))):
        return (f'<p class="small">peak jerk {fmt(r["peak_jerk"])} m/s³, first shuffle p-p '
                f"{fmt(r['first_shuffle_pp'])} m/s², damping ratio {fmt(r['damping_ratio'])}, response "
                f"delay {fmt(r['response_delay'])} s, backlash crossings {fmt(r['bl_crossings'])}, max "
                f"impact {fmt(r['bl_max_impact_speed'])} rad/s, energy residual "
                f"{fmt(r['energy_residual'])}</p>")
    return (f'<p class="small">{esc(r["class"])} from {fmt(r["man_t0"])} s to '
            f"{fmt(r['man_t1'])} s ({fmt(r['manoeuvre_time'])} s), locked at the end: "
            f"{'yes' if r['lockup'] == 1.0 else 'no'}; peak jerk {fmt(r['manoeuvre_peak_jerk'])} m/s³, "
            f"max impact {fmt(r['manoeuvre_impact_speed'])} rad/s, lowest engine speed "
            f"{fmt(r['omega_e_min'])} rad/s, clutch energy {fmt(r['clutch_energy'])} J, energy "
            f"residual {fmt(r['energy_residual'])}</p>")


def _crossing_rows(cid, crossings) -> list[str]:
    """The backlash table's rows of one case (times in s, impact speeds in rad/s)."""
    link = f'<td><a href="#{anchor(cid)}">{esc(cid)}</a></td>'
    if not crossings:
        return [f"<tr>{link}<td colspan=8>no crossing</td></tr>"]
    return [f'<tr>{link}<td class="num">{i}</td>'
            f"<td>{'Down → Up' if c.direction > 0 else 'Up → Down'}</td>"
            f'<td class="num">{c.t_leave:.4f}</td><td class="num">{c.t_contact:.4f}</td>'
            f'<td class="num">{c.time_in_gap:.4f}</td><td class="num">{c.impact_speed:+.3f}</td>'
            f'<td class="num">{c.reversal if c.reversal >= 0 else "before first"}</td>'
            f"<td class=\"{'fail' if c.against else ''}\">{'yes' if c.against else 'no'}</td></tr>"
            for i, c in enumerate(crossings, start=1)]


def worst_block(camp, cid, reqs, stored_row=None):
    """Replay one worst case and draw it.

    Parameters
    ----------
    camp : Campaign
        The campaign of the case.
    cid : str
        The case id.
    reqs : sequence of str
        The requirements it is the worst case of (their ids, linked).
    stored_row : dict, optional
        Its row in ``indices.csv``, to say whether the replay reproduces it.

    Returns
    -------
    (list of str, list of str, (str, dict))
        Its heading, text and figure (section 4), its backlash rows (section 5), and (case id, its
        energy balance in J).
    """
    ev = case_evidence(camp, cid, stored_row)
    r, same = ev.row, ev.same
    links = ", ".join(f'<a href="#req-{esc(x)}">{esc(x)}</a>' for x in reqs)
    out = [f'<h3 id="{anchor(cid)}">{esc(cid)}: {esc(r["controller"])} on {esc(r["scenario"])} '
           f"({esc(r['class'])})</h3>",
           f'<p class="small">worst case of: {links}. Gear {r["gear"]}, {fmt(r["speed_kmh"])} km/h, '
           f"seed {ev.seed}; parameters: {esc(_params_text(ev.params))}. Replay: "
           f"<code>{esc(f'drivesynth verify {campaign_ref(camp)} --case {cid} --trace case.csv')}</code>. "
           + ("Replayed indices equal the stored ones." if same else
              "<b>Replayed indices differ from indices.csv (the code or the specs changed since the "
              "run).</b>" if same is False else "") + "</p>",
           _figures_text(r),
           figure(trace_figure(ev, f"{cid}: {r['controller']} on {r['scenario']}"), f"traces of {cid}")]
    return out, _crossing_rows(cid, ev.crossings), (cid, ev.energy)


def hm_section(agreement, why_not: str | None = None) -> str:
    """Section 6: H_m against H_M (shuffle frequency and damping per gear, three manoeuvres on both).

    Parameters
    ----------
    agreement : drivesynth.verify.evidence.Agreement or None
        The comparison (None: left out, ``why_not`` says why).
    why_not : str, optional
        HTML of the sentence shown instead of the comparison.

    Returns
    -------
    str
        HTML.
    """
    out = ['<h2 id="hm">6. Reduced model H_m against the detailed model H_M</h2>',
           '<p class="explain">The controllers are designed on the reduced model H_m (a few linear modes per '
           "gear) and verified here on the detailed hybrid model H_M. This section shows how close the two "
           "models are: the shuffle (driveline oscillation) frequency and damping per gear, and three "
           "manoeuvres simulated on both (H_M solid, H_m dashed). Small differences mean the design model "
           "is trustworthy.</p>"]
    if agreement is None:
        out.append(f"<p>{why_not or 'Left out.'}</p>")
        return "\n".join(out)
    cmp = agreement.figures
    out.append("<table><tr><th>gear</th><th>H_m f_d [Hz]</th><th>H_m ζ</th><th>H_M f_d [Hz]</th><th>H_M ζ</th>"
               "<th>frequency error</th></tr>")
    for r in cmp["shuffle"]:
        hM = r["H_M"] or {}
        err = f"{100 * r['f_rel_error']:+.2f} %" if r["f_rel_error"] is not None else "n/a"
        out.append(f'<tr><td>{r["gear"]}</td><td class="num">{fmt(r["H_m"]["f_d_hz"])}</td>'
                   f'<td class="num">{fmt(r["H_m"]["zeta"])}</td><td class="num">{fmt(hM.get("f_d_hz"))}</td>'
                   f'<td class="num">{fmt(hM.get("zeta"))}</td><td class="num">{err}</td></tr>')
    out.append("</table>")
    out.append("<p>Targets: " + ", ".join(f"{esc(k)} <b class=\"{'pass' if v['met'] else 'fail'}\">"
                                          f"{'met' if v['met'] else 'missed'}</b>" for k, v in cmp["targets"].items())
               + "</p>")
    for name, (hM, hm, ht) in agreement.traces.items():
        s = cmp["scenarios"][name]
        ss = s["steady_state"]["v_rel_error"]
        out.append(f"<h3>{esc(name)}</h3><p class=\"small\">{esc(s.get('description') or '')} Steady-state speed "
                   f"error {100 * ss:+.3f} %, engine speed difference rms {fmt(s['engine_speed_rpm_diff']['rms'])} "
                   "rpm.</p>")
        out.append(figure(comparison_figure(hM, hm, ht), f"H_m vs H_M on {name}", "1000px"))
    src = ("run for this report" if agreement.origin == "computed" else
           f"reused from <code>{esc(agreement.origin)}</code>: the same vehicle, scenarios and code gave it "
           "earlier (the comparison depends on nothing else; delete the file to run it again)")
    out.append(f'<p class="small">The comparison was {src}.</p>')
    return "\n".join(out)
