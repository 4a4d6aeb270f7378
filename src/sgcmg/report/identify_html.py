"""The self-contained HTML report of an identification (figures embedded as base64 PNG).

Every number from ``fit.json`` is written as
``<span class="num" data-key="PATH" data-value="REPR">shown</span>``, PATH a slash path into
``fit.json``, as in the seed study's report, so a test can read them back.
"""

from __future__ import annotations

import base64
import html
from pathlib import Path

from .html import CHECK_SCRIPT, CSS
from .labels import number_span, table_value

__all__ = ["build_identify_report", "build_static_report"]


def _key(k: str) -> str:
    return k.replace("/", "%2F")


def _img(folder: Path, fig: dict, i: int) -> str:
    b64 = base64.b64encode((folder / fig["file"]).read_bytes()).decode("ascii")
    return (f'<figure id="fig{i}"><img alt="{html.escape(fig["caption"])}" src="data:image/png;base64,{b64}">'
            f'<figcaption>Figure {i}. {html.escape(fig["caption"])} ({html.escape(fig["file"])})</figcaption></figure>')


def _parameters(data: dict) -> str:
    rows = []
    for k, v in data["parameters"].items():
        p = f"parameters/{_key(k)}"
        ci, cit = v.get("ci95"), v.get("ci95_total")
        ci_txt = (f"[{number_span(p + '/ci95/0', ci[0])}, {number_span(p + '/ci95/1', ci[1])}]" if ci else "—")
        cit_txt = (f"[{number_span(p + '/ci95_total/0', cit[0])}, {number_span(p + '/ci95_total/1', cit[1])}]"
                   if cit else "—")
        rel = (abs(v["std_error"] / v["estimate"]) if v.get("std_error") is not None and v["estimate"] else None)
        role = {"requested": "asked for" if data.get("fit_requested") else "default of the kind",
                "offset": "sensor offset (nuisance)", "nuisance": "freed for the replay (nuisance)"}[v["role"]]
        rows.append(
            f"<tr><td><code>{html.escape(k)}</code></td><td>{html.escape(v['unit'])}</td>"
            f"<td>{number_span(p + '/prior', v['prior'])}</td><td>{number_span(p + '/estimate', v['estimate'])}</td>"
            f"<td>{number_span(p + '/std_error', v.get('std_error'))}</td><td>{table_value(rel)}</td><td>{ci_txt}</td>"
            f"<td>{number_span(p + '/std_error_total', v.get('std_error_total'))}</td><td>{cit_txt}</td>"
            f"<td>{'yes' if v['identified'] else '<b>no</b> (prior kept)'}</td><td>{role}</td></tr>")
    return ("<table><tr><th>key</th><th>unit</th><th>prior</th><th>estimate</th><th>statistical standard error</th>"
            "<th>relative</th><th>95 % statistical interval</th><th>total standard error</th>"
            "<th>95 % total interval</th><th>estimated</th><th>role</th></tr>" + "".join(rows) + "</table>")


def _parts(data: dict) -> str:
    """Each estimated key's total standard error, term by term (they add in quadrature)."""
    est = {k: v for k, v in data["parameters"].items() if v.get("uncertainty_parts")}
    if not est:
        return ""
    names = list(dict.fromkeys(n for v in est.values() for n in v["uncertainty_parts"]))
    head = "".join(f"<th><small>{html.escape(n)}</small></th>" for n in names)
    rows = []
    for k, v in est.items():
        cells = "".join(f"<td>{number_span(f'parameters/{_key(k)}/uncertainty_parts/{_key(n)}', v['uncertainty_parts'][n])}"
                        f"</td>" if n in v["uncertainty_parts"] else "<td>—</td>" for n in names)
        rows.append(f"<tr><td><code>{html.escape(k)}</code></td>{cells}"
                    f"<td>{number_span(f'parameters/{_key(k)}/std_error_total', v.get('std_error_total'))}</td></tr>")
    return ("<p>Where each total standard error comes from (1 sigma, the key's unit; the terms add in quadrature): "
            "the statistical part, the model error, the keys held at their prior (<i>prior</i>), the friction "
            "sign bands (<i>numerics</i>) and the keys of <code>[consider]</code> (<i>consider</i>).</p>"
            f"<div class='wide'><table><tr><th>key</th>{head}<th>total</th></tr>{''.join(rows)}</table></div>")


def _diagnostics(data: dict) -> str:
    diag = data.get("diagnostics") or {}
    recs = diag.get("records", {})
    if not recs:
        return "<p>No residual diagnostics.</p>"
    warn = diag.get("warnings", [])
    head = ("<p class='ok'>Every diagnostic passed.</p>" if not warn else
            "<ul>" + "".join(f"<li class='bad'>{html.escape(w)}</li>" for w in warn) + "</ul>")
    rows = []
    for label, e in recs.items():
        base = f"diagnostics/records/{_key(label)}/channels"
        for name, c in e["channels"].items():
            nz = c.get("noise") or {}
            rows.append(
                f"<tr><td>{html.escape(label)}</td><td>{name}</td>"
                f"<td>{number_span(f'{base}/{name}/whiteness/p_value', c['whiteness']['p_value'])}</td>"
                f"<td>{number_span(f'{base}/{name}/trend/change', c['trend']['change'])} "
                f"(p {number_span(f'{base}/{name}/trend/p_value', c['trend']['p_value'])})</td>"
                f"<td>{number_span(f'{base}/{name}/noise/ratio', nz.get('ratio'))}</td></tr>")
        g = e.get("consistency", {}).get("torque_gain")
        if g:
            rows.append(f"<tr><td>{html.escape(label)}</td><td>torque sensor / K_t·i_q·N</td><td colspan='2'>gain "
                        f"{number_span(f'diagnostics/records/{_key(label)}/consistency/torque_gain/gain', g['gain'])}"
                        f"</td><td>{'passed' if g['passed'] else '<b>failed</b>'}</td></tr>")
        step = e.get("step")
        if step and step["channels"]:
            name, c = max(step["channels"].items(), key=lambda item: item[1]["ratio"])
            rows.append(f"<tr><td>{html.escape(label)}</td><td>plant step: {step['refined']} against "
                        f"{step['substeps']} per tick</td><td colspan='2'>moves {name} by {c['rms_change']:.3g} "
                        f"{html.escape(c['unit'])} RMS</td><td>{c['ratio']:.3g} "
                        f"({'resolved' if step['resolved'] else '<b>not resolved</b>'})</td></tr>")
    return (head + "<table><tr><th>record</th><th>signal</th><th>whiteness (Ljung–Box p)</th>"
            "<th>trend over the record (p)</th><th>residual RMS / noise</th></tr>" + "".join(rows) + "</table>")


def _unidentifiable(data: dict) -> str:
    u = data["unidentifiable"]
    bound = data.get("at_bound") or {}
    out = "<p>Every candidate key was determined by these records.</p>" if not u else (
        "<table><tr><th>key</th><th>why it is kept at its prior</th></tr>"
        + "".join(f"<tr><td><code>{html.escape(k)}</code></td><td>{html.escape(r)}</td></tr>" for k, r in u.items())
        + "</table>")
    if bound:
        out += ("<table><tr><th>key</th><th>on a bound</th></tr>"
                + "".join(f"<tr><td><code>{html.escape(k)}</code></td><td>{html.escape(r)}</td></tr>"
                          for k, r in bound.items()) + "</table>")
    return out


def _correlation(data: dict) -> str:
    keys, m = data["correlation"]["keys"], data["correlation"]["matrix"]
    if not keys:
        return "<p>No key was estimated.</p>"
    short = [k.split("@")[0].split(".", 1)[1] + ("@" + k.split("@")[1] if "@" in k else "") for k in keys]
    head = "".join(f"<th><small>{html.escape(s)}</small></th>" for s in short)
    rows = []
    for i, k in enumerate(keys):
        cells = "".join(f"<td class='c{min(9, int(abs(m[i][j]) * 10))}'>{number_span(f'correlation/matrix/{i}/{j}', m[i][j])}"
                        f"</td>" for j in range(len(keys)))
        rows.append(f"<tr><th><small>{html.escape(k)}</small></th>{cells}</tr>")
    return f"<div class='wide'><table><tr><th></th>{head}</tr>{''.join(rows)}</table></div>"


def _residuals(data: dict) -> str:
    rows = []
    for label, chans in data["residuals"].items():
        w = data["weights"].get(label, {})
        for name, rms in chans.items():
            ww = w.get(name, {})
            p = f"residuals/{_key(label)}/{name}"
            rows.append(f"<tr><td>{html.escape(label)}</td><td>{name}</td><td>{html.escape(ww.get('unit', ''))}</td>"
                        f"<td>{number_span(p, rms)}</td>"
                        f"<td>{number_span(f'weights/{_key(label)}/{name}/noise', ww.get('noise'))}</td>"
                        f"<td>{number_span(f'weights/{_key(label)}/{name}/sigma', ww.get('sigma'))}</td>"
                        f"<td>{html.escape(ww.get('noise_source', ''))}</td></tr>")
    return ("<table><tr><th>experiment</th><th>signal</th><th>unit</th><th>residual RMS</th>"
            "<th>noise after processing</th><th>weight σ</th><th>noise from</th></tr>" + "".join(rows) + "</table>")


def _validation(data: dict) -> str:
    v = data.get("validation")
    if not v:
        return ("<p>No holdout experiment: add one (<code>holdout = true</code>) to test the identified set on a "
                "record it was not fitted to.</p>")

    def rel(x, rec):
        return None if (x is None or not rec) else x / rec - 1.0
    rows = []
    for label, e in v.items():
        p = f"validation/{_key(label)}"
        rec = e.get("recorded")
        rows.append(f"<tr><td>{html.escape(label)}</td><td>{number_span(p + '/recorded', rec, 'rad/s')}</td>"
                    f"<td>{number_span(p + '/prior', e.get('prior'), 'rad/s')} ({table_value(rel(e.get('prior'), rec))})</td>"
                    f"<td>{number_span(p + '/identified', e.get('identified'), 'rad/s')} "
                    f"({table_value(rel(e.get('identified'), rec))})</td></tr>")
    return ("<p>Each holdout's gimbal-rate error RMS: the rate from <code>gimbal_angle</code> by central differences at "
            "the record's rate, minus <code>gimbal_rate_cmd</code>, after <code>metrics.start</code>; computed the same "
            "way from the record and from each replay (relative difference to the record in brackets).</p>"
            "<table><tr><th>holdout</th><th>recorded</th><th>prior predicts</th><th>identified predicts</th></tr>"
            + "".join(rows) + "</table>")


def _first_stage(data: dict) -> str:
    rows = []
    for label, e in data["first_stage"].items():
        est = ", ".join(f"{html.escape(k)} = {number_span(f'first_stage/{_key(label)}/estimates/{_key(k)}', v)}"
                        for k, v in e["estimates"].items()) or "none (no closed form for this record)"
        note = html.escape(str(e["detail"].get("note", "")))
        rows.append(f"<tr><td>{html.escape(label)}</td><td>{est}</td><td>{'yes' if e['used'] else 'no'}</td>"
                    f"<td>{note}</td></tr>")
    return ("<table><tr><th>experiment</th><th>estimates without simulation</th><th>used as the start</th>"
            "<th>note</th></tr>" + "".join(rows) + "</table>")


def _experiments(data: dict) -> str:
    rows = "".join(
        f"<tr><td>{html.escape(e['label'])}</td><td>{e['kind']}</td><td>{'holdout' if e['holdout'] else 'fitted'}</td>"
        f"<td>{'yes' if e['locked_gimbal'] else 'no'}</td><td>{table_value(e['cutoff_hz'])} Hz</td>"
        f"<td><code>{html.escape(', '.join(f'{k} = {v}' for k, v in e['set'].items())) or '—'}</code></td></tr>"
        for e in data["experiments"])
    return ("<table><tr><th>record</th><th>kind</th><th>use</th><th>gimbal locked</th><th>low-pass</th>"
            "<th>bench settings (set)</th></tr>" + rows + "</table>")


EXTRA_CSS = """
.c9,.c8{background:#f4b4b4}.c7,.c6{background:#f8d8c8}.c5,.c4{background:#fbeee0}
"""


def build_identify_report(data: dict, figures: list[dict], folder: Path) -> str:
    """The report as one HTML string: ``data`` is the content of fit.json, figures read from ``folder``."""
    folder = Path(folder)
    figs = "".join(_img(folder, f, i + 1) for i, f in enumerate(figures))
    t = data["timing"]
    verdict = ('<span class="ok">converged</span>' if data["converged"]
               else '<span class="bad">did not converge</span>')
    der = data.get("derived", {})

    def dnum(lab, key, unit):
        return number_span(f"derived/{lab}/{key}", der.get(lab, {}).get(key), unit)
    return f"""<!DOCTYPE html>
<html lang="en"><head><meta charset="utf-8">
<title>sgcmg identification: {html.escape(Path(data['file']).name)}</title>
<style>{CSS}{EXTRA_CSS}</style></head>
<body>
<h1>Identification of the servo from bench records: {html.escape(Path(data['file']).name)}</h1>
<p>Prior: <code>{html.escape(str(data['base']))}</code>. The fit {verdict}
({html.escape(data['message'])}) after {number_span('iterations', data['iterations'])} least-squares iterations;
weighted cost {number_span('cost', data['cost'])}; {number_span('timing/cases', t.get('cases'))} simulated cases in
{number_span('timing/total_s', t.get('total_s'), 's')} (median Jacobian {number_span('timing/jacobian_s_median', t.get('jacobian_s_median'), 's')}).
All values SI.</p>

<h2>1. Records</h2>
{_experiments(data)}

<h2>2. Estimates</h2>
<p>The <b>statistical</b> standard error is what the records' noise leaves: each signal's noise variance estimated
from its own residuals (an autoregressive process, in a sandwich covariance of the fit), and the 95 % statistical
interval the estimate ± the Student quantile of the effective sample size times it.  The <b>total</b> adds the
model error ({number_span('model_error', data.get('model_error'))} of each signal's RMS) and the consider terms: the
keys left at their prior (known to ±{number_span('prior_uncertainty', data.get('prior_uncertainty'))} of their value,
1 sigma), the friction sign bands and the keys of <code>[consider]</code>; its interval is ± 1.96 total standard
errors.</p>
{_parameters(data)}
{_parts(data)}
<p>Two-inertia model of the identified set: resonance {dnum('identified', 'resonance_frequency_hz', 'Hz')}
(prior {dnum('prior', 'resonance_frequency_hz', 'Hz')}), anti-resonance
{dnum('identified', 'antiresonance_frequency_hz', 'Hz')} (prior {dnum('prior', 'antiresonance_frequency_hz', 'Hz')}),
motor-side inertia {dnum('identified', 'motor_side_inertia', 'kg·m²')}.</p>

<h2>3. Keys these records cannot determine</h2>
{_unidentifiable(data)}

<h2>4. Correlation of the estimates</h2>
{_correlation(data)}

<h2>5. Residuals and weights</h2>
<p>Record and replay go through the same processing (rates from angles by central differences, a zero-phase
low-pass at the experiment's cutoff, decimation to that band); each signal is weighted by its noise after that
processing, or by its own residual where the model matches it less well than that.</p>
{_residuals(data)}

<h3>Residual diagnostics</h3>
{_diagnostics(data)}

<h2>6. Prediction of records not fitted</h2>
{_validation(data)}

<h2>7. First stage (no simulation)</h2>
{_first_stage(data)}

<h2>8. Figures</h2>
{figs}
<div id="render-check" data-images="0" data-loaded="0">images not checked (scripts off)</div>
<script>{CHECK_SCRIPT}</script>
</body></html>
"""


def _static_parameters(data: dict) -> str:
    rows = []
    for k, v in data["parameters"].items():
        p = f"parameters/{_key(k)}"
        ci = v.get("ci95")
        ci_txt = (f"[{number_span(p + '/ci95/0', ci[0])}, {number_span(p + '/ci95/1', ci[1])}]" if ci else
                  html.escape(v.get("held", "—")))
        rows.append(f"<tr><td><code>{html.escape(k)}</code></td><td>{html.escape(v['unit'])}</td>"
                    f"<td>{number_span(p + '/prior', v['prior'])}</td>"
                    f"<td>{number_span(p + '/estimate', v['estimate'])}</td>"
                    f"<td>{number_span(p + '/std_error', v.get('std_error'))}</td><td>{ci_txt}</td>"
                    f"<td>{'offset (nuisance)' if v['nuisance'] else 'law'}</td></tr>")
    return ("<table><tr><th>key</th><th>unit</th><th>prior</th><th>estimate</th><th>standard error</th>"
            "<th>95 % interval</th><th>role</th></tr>" + "".join(rows) + "</table>")


def _comparison(data: dict) -> str:
    mc = data.get("model_comparison")
    if not mc:
        return "<p>One law fitted (<code>--compare-laws</code> fits and ranks every law).</p>"
    laws = sorted((n for n in mc if isinstance(mc[n], dict)), key=lambda n: mc[n]["bic"])
    rows = "".join(
        f"<tr><td><code>{html.escape(n)}</code>{' (best)' if n == mc['best'] else ''}</td>"
        f"<td>{html.escape(mc[n]['formula'])}</td><td>{mc[n]['n_parameters']}</td>"
        f"<td>{number_span(f'model_comparison/{n}/residual_rms', mc[n]['residual_rms'], 'N·m')}</td>"
        f"<td>{number_span(f'model_comparison/{n}/aic', mc[n]['aic'])}</td>"
        f"<td>{number_span(f'model_comparison/{n}/bic', mc[n]['bic'])}</td>"
        f"<td>{number_span(f'model_comparison/{n}/delta_bic', mc[n]['delta_bic'])}</td></tr>" for n in laws)
    return (f"<p>{html.escape(mc['criterion'])}.</p><table><tr><th>law</th><th>form</th><th>k</th>"
            f"<th>residual RMS</th><th>AIC</th><th>BIC</th><th>ΔBIC</th></tr>{rows}</table>")


def _static_records(data: dict) -> str:
    rows = []
    for label, r in data["records"].items():
        ts = r["torque_source"]
        src = ts["source"] + (f" (T = K_t·i_q·N, K_t = {ts['torque_constant_n_m_per_a']:.6g} N·m/A, N = "
                              f"{ts['ratio']:.6g})" if ts["source"] == "motor_current" else "")
        res = r["resample"]["note"] if r["resample"] else "uniform as recorded"
        rows.append(f"<tr><td>{html.escape(label)}</td><td>{html.escape(src)}</td>"
                    f"<td>{html.escape(' − '.join(r['twist_from']))}</td><td>{r['samples_used']} of {r['samples']}"
                    f"</td><td>{html.escape(res)}</td></tr>")
    return ("<table><tr><th>record</th><th>torque</th><th>twist from</th><th>samples fitted</th><th>time grid</th>"
            "</tr>" + "".join(rows) + "</table>")


def build_static_report(data: dict, figures: list[dict], folder: Path) -> str:
    """The report of a static torque–twist fit as one HTML string (``data``: fit.json; figures in ``folder``)."""
    folder = Path(folder)
    figs = "".join(_img(folder, f, i + 1) for i, f in enumerate(figures))
    name = html.escape(Path(data["file"]).name)
    return f"""<!DOCTYPE html>
<html lang="en"><head><meta charset="utf-8">
<title>sgcmg identification: {name}</title>
<style>{CSS}{EXTRA_CSS}</style></head>
<body>
<h1>Compliance law fitted to static torque–twist records: {name}</h1>
<p>Prior: <code>{html.escape(str(data['base']))}</code>. Law <code>{html.escape(data['law'])}</code>:
{html.escape(data['formula'])}; fitted by least squares on (twist, torque), no replay through the kernel.
The intervals are the estimate ± the Student quantile ({number_span('noise_model/quantile',
data['noise_model']['quantile'])}) times the standard error from the residuals' own noise (an autoregressive
process, in a sandwich covariance). All values SI.</p>
<h2>1. Records</h2>
{_static_records(data)}
<h2>2. Estimates</h2>
{_static_parameters(data)}
{_parts(data)}
<h2>3. Compliance laws compared</h2>
{_comparison(data)}
<h2>4. Figures</h2>
{figs}
<div id="render-check" data-images="0" data-loaded="0">images not checked (scripts off)</div>
<script>{CHECK_SCRIPT}</script>
</body></html>
"""
