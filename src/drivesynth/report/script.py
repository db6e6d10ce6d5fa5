"""The page's own figure renderer: a small script, inline in the report, that draws every figure spec of
:mod:`drivesynth.report.figures` on a canvas when the page is opened.

Nothing is loaded from the network.  Three kinds of figure:

* ``lines``: panels stacked over one time axis; sampled channels (decoded from
  :func:`drivesynth.report.figures.encode`, drawn at full resolution with the extremes of every pixel
  column kept, so no peak is lost) and state channels (steps); red lines at the backlash contacts, grey
  spans for a shift or launch;
* ``box``: one box per (scenario class, controller) with its whiskers and outliers, and the requirement
  limits as dashed red lines;
* ``dots``: every case's value per (scenario class, controller), log scale.

Pointing at a figure shows the values under the pointer (every channel at that time; a box's statistics)
in the line below it.  A figure is drawn when it comes near the window (every one before printing), in
the place kept for it, and redrawn when the window's width changes.
"""

from __future__ import annotations

__all__ = ["SCRIPT"]

#: The renderer (JavaScript), inlined once at the end of the page.
SCRIPT = r"""
(function () {
"use strict";
var FONT = "12px DejaVu Sans, Arial, sans-serif", SMALL = "10.5px DejaVu Sans, Arial, sans-serif";
var TOP = 24, GAP = 8, BOTTOM = 38;

function decode(e) {
  var s = atob(e[2]), n = s.length >> 1, y = new Float64Array(n), lo = e[0], st = e[1];
  for (var i = 0; i < n; i++) {
    var q = s.charCodeAt(2 * i) | (s.charCodeAt(2 * i + 1) << 8);
    y[i] = q === 65535 ? NaN : lo + st * q;
  }
  return y;
}
function times(ax) {
  if (ax.xs) return decode(ax.xs);
  var x = new Float64Array(ax.n);
  for (var i = 0; i < ax.n; i++) x[i] = ax.x0 + ax.dx * i;
  return x;
}
function fmt(v) {
  if (v === 0) return "0";
  var a = Math.abs(v);
  if (a >= 1e5 || a < 1e-3) return v.toExponential(1).replace("e+", "e").replace(".0e", "e");
  return String(+v.toPrecision(4));
}
function fmtv(v) {
  if (v === null || v === undefined || v !== v) return "\u2013";
  var a = Math.abs(v);
  if (a !== 0 && (a >= 1e5 || a < 1e-3)) return v.toExponential(3);
  return String(+v.toPrecision(5));
}
function linTicks(lo, hi, n) {
  var raw = (hi - lo) / Math.max(n, 1), p = Math.pow(10, Math.floor(Math.log10(raw))), m = raw / p;
  var st = (m < 1.5 ? 1 : m < 3 ? 2 : m < 7 ? 5 : 10) * p, out = [];
  for (var k = Math.ceil(lo / st - 1e-9); k * st <= hi + st * 1e-9; k++) {
    var v = Math.abs(k) < 1e-12 ? 0 : k * st;
    out.push([v, fmt(v)]);
  }
  return out;
}
function logTicks(lo, hi) {
  var a = Math.ceil(Math.log10(lo) - 1e-9), b = Math.floor(Math.log10(hi) + 1e-9), out = [];
  var st = Math.max(1, Math.ceil((b - a + 1) / 8));
  for (var k = a; k <= b; k += st) out.push([Math.pow(10, k), "1e" + k]);
  return out;
}
function range(vals, log, extra) {
  var lo = Infinity, hi = -Infinity;
  function take(v) { if (v === v && (!log || v > 0)) { if (v < lo) lo = v; if (v > hi) hi = v; } }
  vals.forEach(function (a) { for (var i = 0; i < a.length; i++) take(a[i]); });
  (extra || []).forEach(take);
  if (!(hi >= lo)) { lo = log ? 1e-12 : 0; hi = log ? 1 : 1; }
  if (log) {
    var a = Math.log10(lo), b = Math.log10(hi), d = Math.max((b - a) * 0.06, 0.3);
    return [Math.pow(10, a - d), Math.pow(10, b + d)];
  }
  var pad = hi > lo ? (hi - lo) * 0.06 : (Math.abs(hi) * 0.1 || 1);
  return [lo - pad, hi + pad];
}
function scale(lo, hi, p0, p1, log) {
  if (log) {
    var a = Math.log10(lo), b = Math.log10(hi);
    return function (v) { return p0 + (Math.log10(v) - a) / (b - a) * (p1 - p0); };
  }
  return function (v) { return p0 + (v - lo) / (hi - lo) * (p1 - p0); };
}
function seg(g, x0, y0, x1, y1) { g.beginPath(); g.moveTo(x0, y0); g.lineTo(x1, y1); g.stroke(); }
function setup(div, h) {
  var c = div.querySelector("canvas");
  if (!c) {
    c = document.createElement("canvas");
    div.insertBefore(c, div.firstChild);
    var cur = document.createElement("div");
    cur.className = "cur";
    div.appendChild(cur);
    var ro = document.createElement("div");
    ro.className = "readout";
    div.appendChild(ro);
  }
  var w = Math.max(300, div.clientWidth), r = window.devicePixelRatio || 1;
  c.width = Math.round(w * r); c.height = Math.round(h * r);
  c.style.width = w + "px"; c.style.height = h + "px";
  var g = c.getContext("2d");
  g.setTransform(r, 0, 0, r, 0, 0);
  g.clearRect(0, 0, w, h);
  g.fillStyle = "#fff"; g.fillRect(0, 0, w, h);
  return {c: c, g: g, w: w, h: h, cur: div.querySelector(".cur"), ro: div.querySelector(".readout")};
}
function yaxis(g, L, T, W, H, yt, Y, label) {
  g.lineWidth = 1; g.strokeStyle = "#e4e4e4"; g.setLineDash([]);
  yt.forEach(function (t) { var y = Math.round(Y(t[0])) + 0.5; if (y >= T && y <= T + H + 1) seg(g, L, y, L + W, y); });
  g.fillStyle = "#333"; g.font = SMALL; g.textAlign = "right"; g.textBaseline = "middle";
  yt.forEach(function (t) { var y = Y(t[0]); if (y >= T - 1 && y <= T + H + 1) g.fillText(t[1], L - 4, y); });
  g.save(); g.translate(11, T + H / 2); g.rotate(-Math.PI / 2);
  g.textAlign = "center"; g.font = SMALL; g.fillText(label, 0, 0); g.restore();
}
function border(g, L, T, W, H) {
  g.strokeStyle = "#999"; g.lineWidth = 1; g.setLineDash([]); g.strokeRect(L + 0.5, T + 0.5, W, H);
}
function legendSize(g, items) {
  g.font = SMALL;
  var w = 0;
  items.forEach(function (it) { w = Math.max(w, g.measureText(it.label).width); });
  return [w + 32, items.length * 14 + 6];
}
function legend(g, items, x, y) {
  var sz = legendSize(g, items), w = sz[0], h = sz[1];
  g.fillStyle = "rgba(255,255,255,0.85)"; g.fillRect(x, y, w, h);
  g.strokeStyle = "#ccc"; g.lineWidth = 1; g.strokeRect(x + 0.5, y + 0.5, w, h);
  g.textBaseline = "middle";
  items.forEach(function (it, k) {
    var yy = y + 10 + 14 * k;
    g.setLineDash([]);
    if (it.box) {
      g.fillStyle = it.color; g.globalAlpha = 0.55; g.fillRect(x + 5, yy - 5, 18, 10); g.globalAlpha = 1;
    } else if (it.dot) {
      g.fillStyle = it.color; g.beginPath(); g.arc(x + 14, yy, 3, 0, 2 * Math.PI); g.fill();
    } else {
      g.strokeStyle = it.color; g.lineWidth = Math.max(it.lw || 1, 1.3); g.setLineDash(it.dash || []);
      seg(g, x + 4, yy, x + 24, yy);
    }
    g.setLineDash([]); g.fillStyle = "#222"; g.textAlign = "left"; g.fillText(it.label, x + 28, yy);
  });
}
// the corner of a panel where the legend hides the fewest samples (matplotlib's loc="best")
function bestCorner(g, p, X, xr, L, T, W, H) {
  var sz = legendSize(g, p.series), w = sz[0], h = sz[1], best = null, fewest = Infinity;
  var corners = [[L + W - w - 4, T + 4], [L + 4, T + 4], [L + W - w - 4, T + H - h - 4], [L + 4, T + H - h - 4]];
  corners.forEach(function (c) {
    var n = 0;
    function count(t, v) {
      var px = X(t), py = p._Y(v);
      if (px >= c[0] && px <= c[0] + w && py >= c[1] && py <= c[1] + h) n++;
    }
    p.series.forEach(function (s) {
      if (s.t === "step") {
        for (var k = 0; k <= 400; k++) {
          var t = xr[0] + (xr[1] - xr[0]) * k / 400;
          count(t, stepAt(s, t));
        }
        return;
      }
      var st = Math.max(1, Math.floor(s._y.length / 800));
      for (var i = 0; i < s._y.length; i += st) count(s._x[i], s._y[i]);
    });
    if (n < fewest) { fewest = n; best = c; }
  });
  return best;
}
function poly(g, xs, ys, X, Y) {
  var pen = false, col = null, mn, mx, fy, ly;
  function flush() {
    if (col === null) return;
    if (!pen) { g.moveTo(col, Y(fy)); pen = true; } else g.lineTo(col, Y(fy));
    if (mn !== mx) { g.lineTo(col, Y(mn)); g.lineTo(col, Y(mx)); }
    g.lineTo(col, Y(ly)); col = null;
  }
  for (var i = 0; i < ys.length; i++) {
    var v = ys[i];
    if (v !== v) { flush(); pen = false; continue; }
    var px = Math.round(X(xs[i]) * 2) / 2;
    if (px !== col) { flush(); col = px; mn = mx = fy = ly = v; }
    else { if (v < mn) mn = v; if (v > mx) mx = v; ly = v; }
  }
  flush();
}
function stepAt(s, t) { var k = 0; while (k + 1 < s.x.length && s.x[k + 1] <= t) k++; return s.y[k]; }
function tickName(p, v) {
  if (!p.yticks) return fmtv(v);
  for (var i = 0; i < p.yticks.length; i++) if (p.yticks[i][0] === v) return p.yticks[i][1];
  return fmtv(v);
}

function drawLines(div, f) {
  var panels = f.panels, hs = panels.map(function (p) { return p.h || 125; });
  var top = f.title ? TOP : 6, H = top + hs.reduce(function (a, b) { return a + b + GAP; }, 0) + BOTTOM;
  var cv = setup(div, H), g = cv.g, R = 10, L = 0;
  panels.forEach(function (p) {
    if (!p._dec) p.series.forEach(function (s) { if (s.t === "line") { s._y = decode(s.y); s._x = times(s.x); } });
    p._dec = true;
    var vals = [], extra = [];
    p.series.forEach(function (s) { if (s.t === "line") vals.push(s._y); else extra = extra.concat(s.y); });
    p._r = p.ylim || range(vals, false, extra);
    p._t = p.yticks || linTicks(p._r[0], p._r[1], Math.max(2, Math.round((p.h || 125) / 32)));
    g.font = SMALL;
    p._t.forEach(function (t) { L = Math.max(L, g.measureText(t[1]).width); });
  });
  L = Math.ceil(L) + 26;
  var W = cv.w - L - R, X = scale(f.xr[0], f.xr[1], L, L + W, false), y0 = top;
  if (f.title) {
    g.fillStyle = "#222"; g.font = FONT; g.textAlign = "center"; g.textBaseline = "middle";
    g.fillText(f.title, L + W / 2, 12);
  }
  var xt = linTicks(f.xr[0], f.xr[1], Math.max(3, Math.round(W / 110)));
  panels.forEach(function (p, k) {
    var h = hs[k], Y = scale(p._r[0], p._r[1], y0 + h, y0, false);
    p._Y = Y; p._T = y0; p._H = h;
    g.strokeStyle = "#eeeeee"; g.lineWidth = 1;
    xt.forEach(function (t) { var x = Math.round(X(t[0])) + 0.5; seg(g, x, y0, x, y0 + h); });
    (f.shade || []).forEach(function (s) {
      g.fillStyle = "rgba(150,150,150,0.22)"; g.fillRect(X(s[0]), y0, X(s[1]) - X(s[0]), h);
    });
    yaxis(g, L, y0, W, h, p._t, Y, p.ylabel);
    g.save(); g.beginPath(); g.rect(L, y0, W, h); g.clip();
    (f.vlines || []).forEach(function (t) {
      g.strokeStyle = "rgba(220,0,0,0.45)"; g.lineWidth = 0.8; seg(g, X(t), y0, X(t), y0 + h);
    });
    p.series.forEach(function (s) {
      g.strokeStyle = s.color; g.lineWidth = s.lw || 1; g.setLineDash(s.dash || []); g.lineJoin = "round";
      g.beginPath();
      if (s.t === "line") poly(g, s._x, s._y, X, Y);
      else {
        for (var i = 0; i < s.x.length; i++) {
          var x = X(s.x[i]), y = Y(s.y[i]);
          if (i === 0) g.moveTo(x, y); else { g.lineTo(x, Y(s.y[i - 1])); g.lineTo(x, y); }
        }
        g.lineTo(X(s.end), Y(s.y[s.y.length - 1]));
      }
      g.stroke(); g.setLineDash([]);
    });
    g.restore();
    border(g, L, y0, W, h);
    var at = bestCorner(g, p, X, f.xr, L, y0, W, h);
    legend(g, p.series, at[0], at[1]);
    y0 += h + GAP;
  });
  var yb = y0 - GAP;
  g.fillStyle = "#333"; g.font = SMALL; g.textAlign = "center"; g.textBaseline = "top";
  xt.forEach(function (t) { g.fillText(t[1], X(t[0]), yb + 4); });
  g.font = FONT; g.fillText(f.xlabel || "", L + W / 2, yb + 19);
  cv.c.onmousemove = function (ev) {
    var b = cv.c.getBoundingClientRect(), x = ev.clientX - b.left;
    if (x < L || x > L + W) { cv.cur.style.display = "none"; return; }
    var t = f.xr[0] + (x - L) / W * (f.xr[1] - f.xr[0]), parts = ["t = " + fmtv(t) + " s"];
    panels.forEach(function (p) {
      var vs = p.series.map(function (s) {
        if (s.t === "step") return s.label + " " + tickName(p, stepAt(s, t));
        var i, xs = s._x;
        if (s.x.dx) i = Math.round((t - s.x.x0) / s.x.dx);
        else { i = 0; while (i + 1 < xs.length && xs[i + 1] <= t) i++; }
        i = Math.max(0, Math.min(xs.length - 1, i));
        return s.label + " " + fmtv(s._y[i]);
      });
      parts.push(p.ylabel + ": " + vs.join(", "));
    });
    cv.cur.style.display = "block"; cv.cur.style.left = x + "px"; cv.cur.style.top = top + "px";
    cv.cur.style.height = (yb - top) + "px";
    cv.ro.textContent = parts.join("  |  ");
  };
  cv.c.onmouseleave = function () { cv.cur.style.display = "none"; };
}

function drawCats(div, f) {
  var h = f.h || 230, cv = setup(div, h + 30), g = cv.g, log = !!f.ylog, items = f.boxes || f.dots;
  var vals = [], extra = [];
  items.forEach(function (b) {
    if (f.kind === "box") { extra.push(b.lo, b.hi); vals.push(b.out); } else vals.push(b.v);
  });
  f.limits.forEach(function (l) { extra.push(l[0]); });
  var r = range(vals, log, extra), yt = log ? logTicks(r[0], r[1]) : linTicks(r[0], r[1], Math.round(h / 36));
  g.font = SMALL;
  var names = f.ctrls.map(function (c, i) {
    return {label: c, color: f.colors[i], box: f.kind === "box", dot: f.kind !== "box"};
  });
  var lw = 0;
  names.forEach(function (n) { lw = Math.max(lw, g.measureText(n.label).width); });
  var tw = 0;
  yt.forEach(function (t) { tw = Math.max(tw, g.measureText(t[1]).width); });
  var L = Math.ceil(tw) + 26, T = 6, W = cv.w - L - lw - 52, n = f.classes.length;
  var X = scale(-0.5, n - 0.5, L, L + W, false), Y = scale(r[0], r[1], T + h, T, log);
  yaxis(g, L, T, W, h, yt, Y, f.ylabel);
  g.save(); g.beginPath(); g.rect(L, T, W, h); g.clip();
  items.forEach(function (b) {
    var col = f.colors[b.c];
    if (f.kind === "box") {
      var x0 = X(b.x - b.w / 2), x1 = X(b.x + b.w / 2), xm = X(b.x), cw = (x1 - x0) / 4;
      g.strokeStyle = "#333"; g.lineWidth = 1;
      seg(g, xm, Y(b.q3), xm, Y(b.hi)); seg(g, xm, Y(b.q1), xm, Y(b.lo));
      seg(g, xm - cw, Y(b.hi), xm + cw, Y(b.hi)); seg(g, xm - cw, Y(b.lo), xm + cw, Y(b.lo));
      g.globalAlpha = 0.55; g.fillStyle = col; g.fillRect(x0, Y(b.q3), x1 - x0, Y(b.q1) - Y(b.q3)); g.globalAlpha = 1;
      g.strokeRect(x0, Y(b.q3), x1 - x0, Y(b.q1) - Y(b.q3));
      g.strokeStyle = "#111"; g.lineWidth = 2; seg(g, x0, Y(b.med), x1, Y(b.med));
      g.strokeStyle = col; g.lineWidth = 1;
      b.out.forEach(function (v) { g.beginPath(); g.arc(xm, Y(v), 2.2, 0, 2 * Math.PI); g.stroke(); });
    } else {
      g.fillStyle = col;
      b.v.forEach(function (v, i) {
        var x = X(b.x + (b.v.length > 1 ? -0.03 + 0.06 * i / (b.v.length - 1) : 0));
        g.beginPath(); g.arc(x, Y(v), 2.2, 0, 2 * Math.PI); g.fill();
      });
    }
  });
  f.limits.forEach(function (l) {
    var y = Y(l[0]);
    g.strokeStyle = "#e00"; g.lineWidth = 1; g.setLineDash([5, 3]); seg(g, L, y, L + W, y); g.setLineDash([]);
    g.fillStyle = "#d00"; g.font = SMALL; g.textAlign = "right"; g.textBaseline = "bottom";
    g.fillText(l[1], L + W - 4, y - 1);
  });
  g.restore();
  border(g, L, T, W, h);
  g.fillStyle = "#333"; g.font = SMALL; g.textAlign = "center"; g.textBaseline = "top";
  f.classes.forEach(function (c, i) { g.fillText(c, X(i), T + h + 5); });
  legend(g, names, L + W + 8, T);
  cv.c.onmousemove = function (ev) {
    var bb = cv.c.getBoundingClientRect(), px = ev.clientX - bb.left, best = null, d = Infinity;
    items.forEach(function (b) { var dd = Math.abs(X(b.x) - px); if (dd < d) { d = dd; best = b; } });
    if (!best || d > Math.max(8, (X(best.w || 0.05) - X(0)) / 2 + 2)) return;
    var cl = f.classes[Math.round(best.x)], c = f.ctrls[best.c], s;
    if (f.kind === "box") {
      var o = best.out;
      s = cl + " \u00b7 " + c + ": " + best.n + " cases, median " + fmtv(best.med) + ", middle half " +
        fmtv(best.q1) + " \u2013 " + fmtv(best.q3) + ", whiskers " + fmtv(best.lo) + " \u2013 " + fmtv(best.hi) +
        ", " + o.length + " outlier(s)" + (o.length ? " from " + fmtv(o[0]) + " to " + fmtv(o[o.length - 1]) : "");
    } else {
      var v = best.v.slice().sort(function (a, b) { return a - b; });
      s = cl + " \u00b7 " + c + ": " + v.length + " cases, median " + fmtv(v[v.length >> 1]) + ", max " +
        fmtv(v[v.length - 1]);
    }
    cv.ro.textContent = s;
  };
}

// the canvas height of a figure (the page keeps its place before it is drawn: links land where they point)
function height(f) {
  if (f.kind !== "lines") return (f.h || 230) + 30;
  var top = f.title ? TOP : 6;
  return top + f.panels.reduce(function (a, p) { return a + (p.h || 125) + GAP; }, 0) + BOTTOM;
}
var figs = [];
function draw(e) {
  var w = e.div.clientWidth;
  if (w === e.w) return;
  e.w = w;
  try { (e.f.kind === "lines" ? drawLines : drawCats)(e.div, e.f); }
  catch (err) { e.div.textContent = "This figure could not be drawn: " + err; }
}
function drawSeen() { figs.forEach(function (e) { if (e.seen) draw(e); }); }
function drawAll() { figs.forEach(function (e) { e.seen = true; draw(e); }); }
function init() {
  document.querySelectorAll("div.fig").forEach(function (div) {
    var s = div.querySelector("script[type='application/json']");
    if (!s) return;
    var e = {div: div, f: JSON.parse(s.textContent), w: -1, seen: false};
    div.style.minHeight = (height(e.f) + 17) + "px";
    figs.push(e);
  });
  // each figure is drawn when it comes near the window (all of them before printing)
  if ("IntersectionObserver" in window) {
    var io = new IntersectionObserver(function (entries) {
      entries.forEach(function (en) {
        if (!en.isIntersecting) return;
        io.unobserve(en.target);
        figs.forEach(function (e) { if (e.div === en.target) { e.seen = true; draw(e); } });
      });
    }, {rootMargin: "800px 0px"});
    figs.forEach(function (e) { io.observe(e.div); });
  } else drawAll();
  window.addEventListener("beforeprint", drawAll);
  var timer = null;
  window.addEventListener("resize", function () { clearTimeout(timer); timer = setTimeout(drawSeen, 150); });
}
if (document.readyState === "loading") document.addEventListener("DOMContentLoaded", init); else init();
})();
"""
