"""A 3D view a reader can rotate, inside the self-contained report: the measured map, the
calibrated imagined cloud and the trajectory by mode, in ``world``.

Written here rather than inlining a WebGL library: a few thousand points and one path need no GPU,
and an orthographic projection drawn on a 2D ``<canvas>`` works in every browser, headless ones
without WebGL included. The data is one ``<script type="application/json">`` block (coordinates
rounded to the centimetre, clouds subsampled with a seeded generator); the script is inline and
fetches nothing. Drag to rotate, wheel (or the buttons) to zoom, tick boxes to hide a layer.
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

__all__ = ["Layer", "viewer_html"]

#: Points drawn per cloud at most (the file stays small; the view stays fluid).
MAX_POINTS = 6000


@dataclass(frozen=True)
class Layer:
    """One thing drawn: a cloud (``kind="points"``) or a path (``"path"``: consecutive points
    joined, each segment coloured ``colors[i]``, dashed where ``dashed[i]``, and laid over a wide
    translucent band of ``band_color`` where ``banded[i]``)."""

    name: str
    points: NDArray[np.float64]
    color: str = "#888888"
    kind: str = "points"
    colors: Sequence[str] | None = None
    dashed: Sequence[bool] | None = None
    banded: Sequence[bool] | None = None
    band_color: str = "#e377c2"


def _rounded(points: NDArray[np.float64], limit: int, seed: int) -> list[list[float]]:
    p = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    p = p[np.all(np.isfinite(p), axis=1)]
    if len(p) > limit:
        keep = np.sort(np.random.default_rng(seed).choice(len(p), size=limit, replace=False))
        p = p[keep]
    rounded: list[list[float]] = np.round(p, 2).tolist()
    return rounded


def viewer_html(layers: Sequence[Layer], element_id: str = "td3d") -> str:
    """The viewer's HTML: a canvas, its controls, the data and the script (no external resource)."""
    data_layers = []
    every = []
    for k, layer in enumerate(layers):
        limit = MAX_POINTS if layer.kind == "points" else 100_000
        pts = _rounded(layer.points, limit, seed=k)
        if not pts:
            continue
        every.append(np.asarray(pts))
        entry: dict[str, object] = {"name": layer.name, "kind": layer.kind, "color": layer.color, "p": pts}
        if layer.colors is not None:
            entry["colors"] = list(layer.colors)
        if layer.dashed is not None:
            entry["dashed"] = [bool(d) for d in layer.dashed]
        if layer.banded is not None and any(layer.banded):
            entry["band"] = [bool(b) for b in layer.banded]
            entry["bandColor"] = layer.band_color
        data_layers.append(entry)
    if not data_layers:
        return "<p class='note'>Nothing to show in 3D.</p>"
    allp = np.concatenate(every)
    lo, hi = np.percentile(allp, 2, axis=0), np.percentile(allp, 98, axis=0)  # far strays do not shrink it
    data = {
        "center": np.round(0.5 * (lo + hi), 3).tolist(),
        "radius": float(max(0.5 * np.linalg.norm(hi - lo), 0.5)),
        "layers": data_layers,
    }
    text = json.dumps(data, separators=(",", ":")).replace("</", "<\\/")
    boxes = "".join(
        f"<label style='margin-right:1em'><input type='checkbox' checked data-layer='{k}'> "
        f"<span style='color:{layer['color']}'>■</span> {layer['name']}</label>"
        for k, layer in enumerate(data_layers)
    )
    return (
        f"<div class='viewer' id='{element_id}-box'>"
        f"<canvas id='{element_id}' width='960' height='560' style='border:1px solid #ddd;background:#fff;"
        "cursor:grab;max-width:100%;touch-action:none' aria-label='3D view: drag to rotate'></canvas>"
        f"<div class='note'>{boxes}<button type='button' data-view='top'>top</button> "
        "<button type='button' data-view='side'>side</button> "
        "<button type='button' data-view='in'>+</button> <button type='button' data-view='out'>−</button> "
        "· drag to rotate, wheel to zoom (world frame, z up; orthographic)</div>"
        f"<script type='application/json' id='{element_id}-data'>{text}</script>"
        f"<script>{_SCRIPT.replace('__ID__', element_id)}</script></div>"
    )


_SCRIPT = """
(function () {
  var cv = document.getElementById('__ID__');
  var data = JSON.parse(document.getElementById('__ID__-data').textContent);
  var ctx = cv.getContext('2d');
  var state = {yaw: -0.9, pitch: 0.45, zoom: 1.0, shown: data.layers.map(function () { return true; })};
  var c = data.center, r = data.radius;
  function project(p) {
    var x = p[0] - c[0], y = p[1] - c[1], z = p[2] - c[2];
    var cy = Math.cos(state.yaw), sy = Math.sin(state.yaw);
    var cp = Math.cos(state.pitch), sp = Math.sin(state.pitch);
    var u = cy * x - sy * y, v = sy * x + cy * y;
    var up = cp * z + sp * v;
    var s = state.zoom * Math.min(cv.width, cv.height) / (2.1 * r);
    return [cv.width / 2 + s * u, cv.height / 2 - s * up];
  }
  function draw() {
    ctx.fillStyle = '#fff';
    ctx.fillRect(0, 0, cv.width, cv.height);
    data.layers.forEach(function (layer, k) {
      if (!state.shown[k]) { return; }
      if (layer.kind === 'points') {
        ctx.fillStyle = layer.color;
        layer.p.forEach(function (p) { var q = project(p); ctx.fillRect(q[0] - 1, q[1] - 1, 2, 2); });
        return;
      }
      if (layer.band) {
        ctx.lineWidth = 10;
        ctx.globalAlpha = 0.35;
        ctx.strokeStyle = layer.bandColor;
        for (var j = 0; j + 1 < layer.p.length; j++) {
          if (!layer.band[j]) { continue; }
          var a0 = project(layer.p[j]), b0 = project(layer.p[j + 1]);
          ctx.beginPath(); ctx.moveTo(a0[0], a0[1]); ctx.lineTo(b0[0], b0[1]); ctx.stroke();
        }
        ctx.globalAlpha = 1.0;
      }
      ctx.lineWidth = 3;
      for (var i = 0; i + 1 < layer.p.length; i++) {
        var a = project(layer.p[i]), b = project(layer.p[i + 1]);
        ctx.strokeStyle = layer.colors ? layer.colors[i] : layer.color;
        ctx.setLineDash(layer.dashed && layer.dashed[i] ? [6, 5] : []);
        ctx.beginPath(); ctx.moveTo(a[0], a[1]); ctx.lineTo(b[0], b[1]); ctx.stroke();
      }
      ctx.setLineDash([]);
    });
  }
  var drag = null;
  cv.addEventListener('pointerdown', function (e) {
    drag = [e.clientX, e.clientY];
    cv.style.cursor = 'grabbing';
  });
  window.addEventListener('pointerup', function () { drag = null; cv.style.cursor = 'grab'; });
  window.addEventListener('pointermove', function (e) {
    if (!drag) { return; }
    state.yaw += 0.01 * (e.clientX - drag[0]);
    state.pitch = Math.max(-1.55, Math.min(1.55, state.pitch + 0.01 * (e.clientY - drag[1])));
    drag = [e.clientX, e.clientY];
    draw();
  });
  cv.addEventListener('wheel', function (e) {
    e.preventDefault();
    state.zoom *= e.deltaY < 0 ? 1.15 : 1 / 1.15;
    draw();
  }, {passive: false});
  var box = document.getElementById('__ID__-box');
  box.querySelectorAll('input[data-layer]').forEach(function (el) {
    el.addEventListener('change', function () { state.shown[+el.dataset.layer] = el.checked; draw(); });
  });
  box.querySelectorAll('button[data-view]').forEach(function (el) {
    el.addEventListener('click', function () {
      var v = el.dataset.view;
      if (v === 'top') { state.yaw = 0; state.pitch = 1.55; }
      if (v === 'side') { state.yaw = 0; state.pitch = 0; }
      if (v === 'in') { state.zoom *= 1.25; }
      if (v === 'out') { state.zoom /= 1.25; }
      draw();
    });
  });
  window.tadreamerViewer = {state: state, draw: draw, layers: data.layers.length};
  draw();
})();
"""
