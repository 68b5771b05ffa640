"""A self-contained interactive HTML voxel viewer (one file, no server).

:func:`write_html_viewer` writes one page: plotly's own ``plotly.min.js``
embedded, the voxels as compact JSON (flat indices as base64 uint32, grouped
by id), and a small script that draws them as WebGL ``scatter3d`` squares
with orbit controls, one checkbox per layer and, for several frames, a frame
slider. It opens from a plain ``file://`` copy with no network. plotly is
only needed to write the page (``pip install "sscp_plugin[vis]"``).
"""
import base64
import html
import json
import math
import re
from dataclasses import dataclass
from typing import Dict, List, Mapping, Optional, Sequence

import numpy as np

from ..core.grid import SEMANTIC_KITTI_GRID, VoxelGrid
from ..core.label_map import IGNORE_INDEX, SEMANTIC_KITTI, LabelMap
from ..core.prior_states import PriorStates
from ..fileio import atomic_write_bytes
from .colors import prior_state_lut, prior_state_names

__all__ = ['ViewerLayer', 'write_html_viewer', 'label_layer', 'prior_layer']


@dataclass
class ViewerLayer:
    """One toggleable layer of a viewer frame.

    Args:
        ids: Integer grid ``[X, Y, Z]`` (train ids, prior state ids, ...).
        palette: ``(K, 3)`` uint8 RGB; row ``k`` is the colour of id ``k``.
        names: The ``K`` legend names.
        hidden: Ids that are not drawn (empty / ignore); ids outside
            ``0..K-1`` are never drawn either.
    """

    ids: np.ndarray
    palette: np.ndarray
    names: Sequence[str]
    hidden: Sequence[int] = (0, IGNORE_INDEX)


def label_layer(ids: np.ndarray,
                label_map: LabelMap = SEMANTIC_KITTI) -> ViewerLayer:
    """A train-id grid (prediction, GT) as a layer; 0 (empty) and 255
    (ignore) are hidden.

    Args:
        ids: ``[X, Y, Z]`` train ids.
        label_map: Palette and class names (SemanticKITTI's by default).

    Returns:
        ViewerLayer: The layer.
    """
    return ViewerLayer(
        np.asarray(ids), label_map.palette, list(label_map.class_names),
        (0, IGNORE_INDEX))


def prior_layer(prior: np.ndarray,
                states: PriorStates,
                label_map: LabelMap = SEMANTIC_KITTI) -> ViewerLayer:
    """A prior state-id grid as a layer.

    The EMPTY (observed free space) and UNKNOWN states are hidden: free
    space drawn everywhere would be a wall of cyan, so only the class (or
    class-less OCCUPIED) states are shown.

    Args:
        prior: ``[X, Y, Z]`` prior state ids.
        states: The prior layout.
        label_map: Palette and class names of the semantic states.

    Returns:
        ViewerLayer: The layer.
    """
    hidden = tuple(s for s in (states.empty, states.unknown) if s is not None)
    return ViewerLayer(
        np.asarray(prior), prior_state_lut(states, label_map.palette),
        prior_state_names(states, label_map.class_names), hidden)


# ---------------------------------------------------------------------- #
def _check_layer(layer, where: str, grid: VoxelGrid) -> None:
    if not isinstance(layer, ViewerLayer):
        raise ValueError(f'{where}: expected a ViewerLayer, got '
                         f'{type(layer).__name__}')
    ids = np.asarray(layer.ids)
    if ids.ndim != 3:
        raise ValueError(f'{where}: ids must be a 3-D [X, Y, Z] grid, got '
                         f'shape {ids.shape}')
    if ids.shape != grid.dims:
        raise ValueError(f'{where}: ids have shape {ids.shape} but the grid '
                         f'is {grid.dims}')
    if not (np.issubdtype(ids.dtype, np.integer) or ids.dtype == bool):
        raise ValueError(f'{where}: ids must be integers, got {ids.dtype}')
    pal = np.asarray(layer.palette)
    if pal.ndim != 2 or pal.shape[1] != 3 or len(pal) == 0:
        raise ValueError(f'{where}: palette must be a (K, 3) RGB table, got '
                         f'shape {pal.shape}')
    if pal.size and (pal.min() < 0 or pal.max() > 255):
        raise ValueError(f'{where}: palette values must lie in 0..255')
    if isinstance(layer.names, str) or len(layer.names) != len(pal):
        n = 1 if isinstance(layer.names, str) else len(layer.names)
        raise ValueError(f'{where}: {n} names for a palette of {len(pal)} '
                         'colours')


def _encode_layer(layer: ViewerLayer, max_voxels: int) -> Dict:
    """The drawn voxels of ``layer``, capped by a deterministic stride."""
    flat = np.asarray(layer.ids).reshape(-1).astype(np.int64)
    pal = np.asarray(layer.palette).astype(np.uint8)
    k = len(pal)
    drawn = (flat >= 0) & (flat < k)
    hidden = [int(h) for h in layer.hidden]
    if hidden:
        drawn &= ~np.isin(flat, hidden)
    sel = np.flatnonzero(drawn)
    total = int(sel.size)
    stride = max(1, math.ceil(total / max_voxels)) if total else 1
    sel = sel[::stride]
    vals = flat[sel]
    order = np.argsort(vals, kind='stable')
    sel, vals = sel[order], vals[order]
    ids, starts = np.unique(vals, return_index=True)
    ends = list(starts[1:]) + [len(vals)]
    classes = []
    for cid, a, b in zip(ids.tolist(), starts.tolist(), ends):
        r, g, bl = (int(c) for c in pal[cid])
        chunk = sel[a:b].astype('<u4').tobytes()
        classes.append({
            'id': cid,
            'name': str(layer.names[cid]),
            'color': f'#{r:02x}{g:02x}{bl:02x}',
            'count': int(b - a),
            'idx': base64.b64encode(chunk).decode('ascii'),
        })
    shown = int(sel.size)
    note = ''
    if stride > 1:
        note = (f'showing {shown:,} of {total:,} voxels '
                f'(every {stride}th, max_voxels={max_voxels:,})')
    return {
        'total': total,
        'shown': shown,
        'stride': stride,
        'note': note,
        'classes': classes
    }


def _payload(path: str, frames, frame_names, grid: VoxelGrid,
             max_voxels: int) -> Dict:
    if isinstance(frames, Mapping):
        raise ValueError(f'{path}: frames must be a sequence of '
                         '{layer name: ViewerLayer} dicts, got one dict')
    frames = list(frames)
    if not frames:
        raise ValueError(f'{path}: no frames to show')
    if frame_names is None:
        frame_names = [str(i) for i in range(len(frames))]
    frame_names = [str(n) for n in frame_names]
    if len(frame_names) != len(frames):
        raise ValueError(f'{path}: {len(frame_names)} frame names for '
                         f'{len(frames)} frames')
    if int(max_voxels) < 1:
        raise ValueError(f'{path}: max_voxels must be >= 1, got {max_voxels}')
    layers: List[str] = []
    out = []
    for name, frame in zip(frame_names, frames):
        if not isinstance(frame, Mapping) or not frame:
            raise ValueError(f'{path}: frame {name!r} must be a non-empty '
                             '{layer name: ViewerLayer} dict')
        enc = {}
        for lname, layer in frame.items():
            lname = str(lname)
            _check_layer(layer, f'{path}: frame {name!r}, layer {lname!r}',
                         grid)
            if lname not in layers:
                layers.append(lname)
            enc[lname] = _encode_layer(layer, int(max_voxels))
        out.append({'name': name, 'layers': enc})
    return {
        'grid': {
            'dims': list(grid.dims),
            'min': list(grid.min_bound),
            'max': list(grid.max_bound),
            'size': grid.voxel_size,
            'zOffset': grid.z_offset,
        },
        'layers': layers,
        'frames': out,
    }


def _plotly_js() -> str:
    try:
        from plotly.offline import get_plotlyjs
    except ImportError as exc:
        raise ImportError(
            'the HTML viewer needs plotly: pip install '
            '"sscp_plugin[vis]" (or pip install plotly)') from exc
    return get_plotlyjs()


def write_html_viewer(path: str,
                      frames: Sequence[Mapping[str, ViewerLayer]],
                      frame_names: Optional[Sequence[str]] = None,
                      grid: VoxelGrid = SEMANTIC_KITTI_GRID,
                      title: str = 'sscp viewer',
                      max_voxels: int = 400_000) -> str:
    """Write a self-contained interactive 3-D viewer of voxel grids.

    Each frame is a ``{layer name: ViewerLayer}`` dict (order = toggle
    order; the first layer is shown, the others start unchecked). Layers may
    differ between frames: a layer's checkbox is disabled on frames that
    lack it. Several frames get a frame slider with previous / next buttons.
    The page exposes ``window.sscpViewer`` (``frame``, ``ready``, ``layers``,
    ``setFrame(i)``, ``setLayer(name, on)``) and sets
    ``document.body.dataset.ready = '1'`` once the first plot is drawn.

    Args:
        path: Output ``.html`` file (written atomically).
        frames: One dict per frame.
        frame_names: One label per frame (default ``'0'``, ``'1'``, ...).
        grid: Geometry of the grids (voxel centres in metres).
        title: Page title.
        max_voxels: Most voxels drawn per layer and frame; above it every
            n-th drawn voxel is kept (a note on the page says so).

    Returns:
        str: ``path``.

    Raises:
        ValueError: bad frames / layers, naming ``path``.
        ImportError: plotly is not installed.
    """
    grid = VoxelGrid.coerce(grid, 'write_html_viewer')
    data = _payload(path, frames, frame_names, grid, max_voxels)
    plotly_js = _plotly_js()
    # '<' only occurs inside JSON strings, where \u003c is the same text
    blob = json.dumps(data, separators=(',', ':')).replace('<', '\\u003c')
    parts = {
        'TITLE': html.escape(str(title)),
        'DATA': blob,
        'SCRIPT': _SCRIPT,
        'PLOTLY': plotly_js.replace('</script', '<\\/script'),
    }
    page = re.sub(r'@@(TITLE|DATA|SCRIPT|PLOTLY)@@',
                  lambda m: parts[m.group(1)], _PAGE)
    atomic_write_bytes(path, page.encode('utf-8'))
    return path


_PAGE = """<!DOCTYPE html>
<html lang="en">
<head>
<meta charset="utf-8">
<title>@@TITLE@@</title>
<style>
html, body { margin: 0; height: 100%; font: 13px sans-serif; }
body { display: flex; flex-direction: column; }
#bar { display: flex; flex-wrap: wrap; gap: 4px 16px; align-items: center;
       padding: 6px 10px; border-bottom: 1px solid #ccc; background: #f6f6f6; }
#bar h1 { font-size: 14px; margin: 0; }
#bar label { white-space: nowrap; }
#bar label.absent { color: #aaa; }
#frame-slider { width: 220px; }
#notes { color: #a40; }
#plot { flex: 1; min-height: 0; }
</style>
</head>
<body>
<div id="bar">
  <h1>@@TITLE@@</h1>
  <span id="frame-controls">
    <button type="button" id="frame-prev" title="previous frame">&#9664;
    </button>
    <input type="range" id="frame-slider" min="0" max="0" step="1" value="0">
    <button type="button" id="frame-next" title="next frame">&#9654;</button>
    <span id="frame-label"></span>
  </span>
  <span id="layer-toggles"></span>
  <label>point size
    <input type="range" id="point-size" min="1" max="12" step="1" value="3">
  </label>
  <span id="notes"></span>
</div>
<div id="plot"></div>
<script type="application/json" id="sscp-data">@@DATA@@</script>
<script>@@PLOTLY@@</script>
<script>@@SCRIPT@@</script>
</body>
</html>
"""

_SCRIPT = r"""
(function () {
  'use strict';
  var DATA = JSON.parse(document.getElementById('sscp-data').textContent);
  var G = DATA.grid, NY = G.dims[1], NZ = G.dims[2];
  var plot = document.getElementById('plot');
  var slider = document.getElementById('frame-slider');
  var label = document.getElementById('frame-label');
  var sizeInput = document.getElementById('point-size');
  var cache = {};
  var on = {};
  DATA.layers.forEach(function (name, i) { on[name] = i === 0; });

  function decode(b64) {
    var bin = atob(b64), n = bin.length >> 2, out = new Uint32Array(n);
    for (var i = 0, j = 0; i < n; i++, j += 4) {
      out[i] = (bin.charCodeAt(j) | (bin.charCodeAt(j + 1) << 8) |
                (bin.charCodeAt(j + 2) << 16) |
                (bin.charCodeAt(j + 3) << 24)) >>> 0;
    }
    return out;
  }

  function points(f, layer, c) {
    var key = f + '/' + layer + '/' + c;
    if (cache[key]) { return cache[key]; }
    var idx = decode(DATA.frames[f].layers[layer].classes[c].idx);
    var n = idx.length, s = G.size;
    var x = new Float32Array(n), y = new Float32Array(n);
    var z = new Float32Array(n);
    for (var i = 0; i < n; i++) {
      var v = idx[i], k = v % NZ, r = (v - k) / NZ, j = r % NY;
      var a = (r - j) / NY;
      x[i] = G.min[0] + (a + 0.5) * s;
      y[i] = G.min[1] + (j + 0.5) * s;
      z[i] = G.min[2] + (k - G.zOffset + 0.5) * s;
    }
    cache[key] = {x: x, y: y, z: z};
    return cache[key];
  }

  function traces(f) {
    var out = [], size = Number(sizeInput.value);
    DATA.layers.forEach(function (layer) {
      var L = DATA.frames[f].layers[layer];
      if (!L) { return; }
      L.classes.forEach(function (cls, c) {
        var p = points(f, layer, c);
        out.push({
          type: 'scatter3d', mode: 'markers', x: p.x, y: p.y, z: p.z,
          name: cls.name, legendgroup: layer,
          legendgrouptitle: {text: layer}, visible: on[layer],
          marker: {size: size, symbol: 'square', color: cls.color,
                   opacity: 1, line: {width: 0}},
          hovertemplate: layer + ': ' + cls.name +
            '<br>x %{x:.1f} y %{y:.1f} z %{z:.1f} m<extra></extra>'
        });
      });
    });
    // two transparent grid corners keep the 3-D scene (axes, camera) drawn
    // when no layer is on: plotly drops a scene without data
    out.push({type: 'scatter3d', mode: 'markers', name: '',
              x: [G.min[0], G.max[0]], y: [G.min[1], G.max[1]],
              z: [G.min[2], G.max[2]], showlegend: false, hoverinfo: 'skip',
              marker: {size: 1, color: 'rgba(0,0,0,0)'}});
    return out;
  }

  // the grid's metric extents: 'data' proportions that stay put when the
  // voxels (and so plotly's data bounds) change between frames
  var ext = [0, 1, 2].map(function (i) { return G.max[i] - G.min[i]; });
  function axis(i, title) {
    return {title: {text: title}, range: [G.min[i], G.max[i]],
            autorange: false, backgroundcolor: '#fff'};
  }
  var layout = {
    uirevision: 'sscp', margin: {l: 0, r: 0, t: 0, b: 0},
    paper_bgcolor: '#fff', showlegend: true,
    legend: {groupclick: 'toggleitem', itemsizing: 'constant',
             x: 1, xanchor: 'right', y: 0.94, yanchor: 'top',
             bgcolor: 'rgba(255,255,255,0.7)'},
    scene: {
      aspectmode: 'manual', dragmode: 'turntable',
      aspectratio: {x: 1, y: ext[1] / ext[0], z: ext[2] / ext[0]},
      xaxis: axis(0, 'x [m]'), yaxis: axis(1, 'y [m]'),
      zaxis: Object.assign(axis(2, 'z [m]'), {nticks: 4}),
      camera: {eye: {x: -0.8, y: -1.0, z: 0.7},
               center: {x: 0, y: 0, z: -0.15}}
    }
  };
  var config = {responsive: true, displaylogo: false};

  var toggles = document.getElementById('layer-toggles');
  var boxes = {};
  DATA.layers.forEach(function (layer) {
    var lab = document.createElement('label');
    var box = document.createElement('input');
    box.type = 'checkbox';
    box.dataset.layer = layer;
    box.checked = on[layer];
    box.addEventListener('change', function () {
      api.setLayer(layer, box.checked);
    });
    lab.appendChild(box);
    lab.appendChild(document.createTextNode(' ' + layer));
    var count = document.createElement('span');
    count.className = 'count';
    lab.appendChild(count);
    toggles.appendChild(lab);
    boxes[layer] = {box: box, label: lab, count: count};
  });

  function refreshControls(f) {
    var frame = DATA.frames[f], notes = [];
    slider.value = String(f);
    label.textContent = frame.name + ' (' + (f + 1) + '/' +
      DATA.frames.length + ')';
    DATA.layers.forEach(function (layer) {
      var L = frame.layers[layer], b = boxes[layer];
      b.box.disabled = !L;
      b.label.className = L ? '' : 'absent';
      b.label.title = L ? '' : 'not in this frame';
      b.count.textContent = L ? ' (' + L.total.toLocaleString('en') +
        ')' : ' (absent)';
      if (L && L.note) { notes.push(layer + ': ' + L.note); }
    });
    document.getElementById('notes').textContent = notes.join('; ');
  }

  // draws run one after another; calls made while one is waiting are
  // merged into it (it reads the state when it starts)
  var queue = Promise.resolve(), pending = null, plotted = false;
  function settle() {
    return new Promise(function (done) {
      requestAnimationFrame(function () { requestAnimationFrame(done); });
    });
  }
  function draw() {
    refreshControls(api.frame);
    if (pending) { return pending; }
    pending = queue.then(function () {
      pending = null;
      var go = plotted ? Plotly.react : Plotly.newPlot;
      plotted = true;
      return go(plot, traces(api.frame), layout, config);
    }).then(settle).then(function () {
      api.drawn += 1;
      document.body.dataset.frame = String(api.frame);
      document.body.dataset.drawn = String(api.drawn);
      if (!api.ready) {
        api.ready = true;
        document.body.dataset.ready = '1';
      }
    }).catch(function (err) { console.error('sscp viewer:', err); });
    queue = pending;
    return pending;
  }

  var api = {
    frame: 0, ready: false, drawn: 0, layers: DATA.layers.slice(),
    frameNames: DATA.frames.map(function (fr) { return fr.name; }),
    setFrame: function (i) {
      i = Math.max(0, Math.min(DATA.frames.length - 1, Math.round(i)));
      api.frame = i;
      return draw();
    },
    setLayer: function (layer, value) {
      on[layer] = !!value;
      boxes[layer].box.checked = !!value;
      return draw();
    }
  };
  window.sscpViewer = api;

  slider.max = String(DATA.frames.length - 1);
  if (DATA.frames.length < 2) {
    document.getElementById('frame-controls').hidden = true;
  }
  slider.addEventListener('input', function () {
    api.setFrame(Number(slider.value));
  });
  document.getElementById('frame-prev').addEventListener('click',
    function () { api.setFrame(api.frame - 1); });
  document.getElementById('frame-next').addEventListener('click',
    function () { api.setFrame(api.frame + 1); });
  sizeInput.addEventListener('input', function () { draw(); });
  draw();
})();
"""
