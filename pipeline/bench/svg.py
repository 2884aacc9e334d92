"""Tiny dependency-free SVG charts for the benchmark report (line/step chart, grouped bars)."""
from __future__ import annotations

from html import escape

PALETTE = ["#1f77b4", "#d62728", "#2ca02c", "#ff7f0e", "#9467bd", "#8c564b", "#e377c2", "#7f7f7f", "#bcbd22", "#17becf"]
W, H, ML, MR, MT, MB = 640, 380, 60, 170, 30, 50


def _frame(title: str, xlabel: str, ylabel: str, xmax: float, ymax: float, xticks, yticks) -> list[str]:
    pw, ph = W - ML - MR, H - MT - MB
    out = [f'<svg xmlns="http://www.w3.org/2000/svg" width="{W}" height="{H}" font-family="sans-serif" font-size="11">',
           f'<rect width="{W}" height="{H}" fill="white"/>',
           f'<text x="{ML}" y="18" font-size="13" font-weight="bold">{escape(title)}</text>',
           f'<line x1="{ML}" y1="{MT + ph}" x2="{ML + pw}" y2="{MT + ph}" stroke="black"/>',
           f'<line x1="{ML}" y1="{MT}" x2="{ML}" y2="{MT + ph}" stroke="black"/>',
           f'<text x="{ML + pw / 2}" y="{H - 10}" text-anchor="middle">{escape(xlabel)}</text>',
           f'<text x="14" y="{MT + ph / 2}" text-anchor="middle" transform="rotate(-90 14 {MT + ph / 2})">{escape(ylabel)}</text>']
    for t in yticks:
        y = MT + ph - ph * t / ymax
        out.append(f'<line x1="{ML}" y1="{y:.1f}" x2="{ML + pw}" y2="{y:.1f}" stroke="#ddd"/>')
        out.append(f'<text x="{ML - 5}" y="{y + 4:.1f}" text-anchor="end">{t:g}</text>')
    for t, lab in xticks:
        x = ML + pw * t / xmax if xmax else ML
        out.append(f'<text x="{x:.1f}" y="{MT + ph + 15}" text-anchor="middle">{escape(str(lab))}</text>')
    return out


def _nice_ticks(vmax: float, n: int = 5) -> tuple[float, list[float]]:
    if vmax <= 0:
        return 1.0, [0, 0.5, 1.0]
    raw = vmax / n
    mag = 10 ** int(f"{raw:e}".split("e")[1])
    step = next(s * mag for s in (1, 2, 2.5, 5, 10) if s * mag >= raw)
    top = step * (int(vmax / step - 1e-9) + 1)
    return top, [round(step * i, 10) for i in range(int(round(top / step)) + 1)]


def _legend(names: list[str]) -> list[str]:
    out = []
    for i, n in enumerate(names):
        y = MT + 10 + 16 * i
        out.append(f'<rect x="{W - MR + 12}" y="{y - 8}" width="12" height="8" fill="{PALETTE[i % len(PALETTE)]}"/>')
        out.append(f'<text x="{W - MR + 28}" y="{y}">{escape(n)}</text>')
    return out


def cdf_chart(series: dict[str, list[float]], title: str, xlabel: str, xmax: float | None = None,
              vline: float | None = None) -> str:
    allv = [v for vs in series.values() for v in vs]
    xmax_raw = xmax or (max(allv) if allv else 1.0)
    top, xt = _nice_ticks(xmax_raw)
    pw, ph = W - ML - MR, H - MT - MB
    out = _frame(title, xlabel, "fraction of tasks (%)", top, 100, [(t, t) for t in xt], [0, 20, 40, 60, 80, 100])
    for i, (name, vs) in enumerate(series.items()):
        n = len(vs)
        if not n:
            continue
        pts, k = [(ML, MT + ph)], 0
        for v in sorted(vs):
            k += 1
            x = ML + pw * min(v, top) / top
            pts.append((x, pts[-1][1]))
            pts.append((x, MT + ph - ph * k / n))
        pts.append((ML + pw, pts[-1][1]))
        d = " ".join(f"{x:.1f},{y:.1f}" for x, y in pts)
        out.append(f'<polyline fill="none" stroke="{PALETTE[i % len(PALETTE)]}" stroke-width="1.8" points="{d}"/>')
    if vline is not None and vline <= top:
        x = ML + pw * vline / top
        out.append(f'<line x1="{x:.1f}" y1="{MT}" x2="{x:.1f}" y2="{MT + ph}" stroke="#888" stroke-dasharray="4 3"/>')
        out.append(f'<text x="{x + 3:.1f}" y="{MT + 10}" fill="#666">{vline:g}</text>')
    out += _legend(list(series))
    out.append("</svg>")
    return "\n".join(out)


def grouped_bars(groups: list[str], series: dict[str, list[float | None]], title: str, ylabel: str,
                 stacked: bool = False) -> str:
    """Bars per group (x) for each series; stacked=True stacks the series instead."""
    if stacked:
        tops = [sum((series[s][g] or 0) for s in series) for g in range(len(groups))]
    else:
        tops = [(v or 0) for vs in series.values() for v in vs]
    top, yt = _nice_ticks(max(tops) if tops else 1.0)
    pw, ph = W - ML - MR, H - MT - MB
    ng, ns = len(groups), max(1, len(series))
    gw = pw / max(1, ng)
    out = _frame(title, "", ylabel, ng, top, [(g + 0.5, groups[g]) for g in range(ng)], yt)
    for g in range(ng):
        base = 0.0
        for i, (name, vs) in enumerate(series.items()):
            v = vs[g] or 0.0
            col = PALETTE[i % len(PALETTE)]
            if stacked:
                bw = gw * 0.6
                x = ML + g * gw + gw * 0.2
                y0 = MT + ph - ph * (base + v) / top
                out.append(f'<rect x="{x:.1f}" y="{y0:.1f}" width="{bw:.1f}" height="{ph * v / top:.1f}" fill="{col}"><title>{escape(name)}: {v:.2f}</title></rect>')
                base += v
            else:
                bw = gw * 0.8 / ns
                x = ML + g * gw + gw * 0.1 + i * bw
                y0 = MT + ph - ph * v / top
                out.append(f'<rect x="{x:.1f}" y="{y0:.1f}" width="{bw:.1f}" height="{ph * v / top:.1f}" fill="{col}"><title>{escape(name)}: {v:.2f}</title></rect>')
    out += _legend(list(series))
    out.append("</svg>")
    return "\n".join(out)
