// A small tiled image viewer on a <canvas>: smooth pan (drag) and zoom (wheel, around the
// cursor), tile pyramids drawn coarse to fine, and an overlay callback for vectors.
//
// Content coordinates: the photo view uses pixel coordinates (u right, v down, (0, 0) the
// centre of the top-left pixel); the map view uses world coordinates (x east, y north),
// so its screen y is flipped. A raster layer maps its level-0 pixel corners to content
// with an affine [a, b, c, d, e, f] (GDAL order: x = a*col + b*row + c, y = d*col + e*row + f).

export class TiledView {
  constructor(canvas, { flipY = false } = {}) {
    this.canvas = canvas;
    this.ctx = canvas.getContext("2d");
    this.flipY = flipY;
    this.layers = [];
    this.cx = 0; this.cy = 0; this.scale = 1;  // content at the centre, screen px per unit
    this.tiles = new Map();                    // url -> {img, ok}
    this.overlays = [];                        // functions (ctx, view) drawn after tiles
    this.onClick = null; this.onHover = null; this.onDblClick = null;
    this.onDragStart = null;                   // (pt) -> handler {move(pt), end(pt)} | null
    this._pending = false;
    this._bind();
    new ResizeObserver(() => this.resize()).observe(canvas.parentElement);
    this.resize();
  }

  resize() {
    const r = this.canvas.parentElement.getBoundingClientRect();
    const dpr = window.devicePixelRatio || 1;
    this.w = Math.max(1, r.width); this.h = Math.max(1, r.height);
    this.canvas.width = Math.round(this.w * dpr); this.canvas.height = Math.round(this.h * dpr);
    this.canvas.style.width = this.w + "px"; this.canvas.style.height = this.h + "px";
    this.dpr = dpr;
    if (this._fit && !this._moved) this.fit(...this._fit);
    this.redraw();
  }

  setLayers(layers) { this.layers = layers; this.redraw(); }

  toScreen(x, y) {
    const sy = this.flipY ? -1 : 1;
    return [this.w / 2 + (x - this.cx) * this.scale, this.h / 2 + sy * (y - this.cy) * this.scale];
  }

  toContent(sx, sy) {
    const f = this.flipY ? -1 : 1;
    return [this.cx + (sx - this.w / 2) / this.scale, this.cy + f * (sy - this.h / 2) / this.scale];
  }

  fit(x0, y0, x1, y1, margin = 0.04) {
    this._fit = [x0, y0, x1, y1, margin]; this._moved = false;
    this.cx = (x0 + x1) / 2; this.cy = (y0 + y1) / 2;
    const sw = Math.abs(x1 - x0) || 1, sh = Math.abs(y1 - y0) || 1;
    this.scale = Math.min(this.w / sw, this.h / sh) * (1 - 2 * margin);
    this.redraw();
  }

  centerOn(x, y) { this.cx = x; this.cy = y; this.redraw(); }

  zoomAt(sx, sy, factor) {
    this._moved = true;
    const [x, y] = this.toContent(sx, sy);
    this.scale = Math.min(Math.max(this.scale * factor, 1e-6), 1e6);
    const [x2, y2] = this.toContent(sx, sy);
    this.cx += x - x2; this.cy += y - y2;
    this.redraw();
  }

  _event(e) {
    const r = this.canvas.getBoundingClientRect();
    const sx = e.clientX - r.left, sy = e.clientY - r.top;
    const [x, y] = this.toContent(sx, sy);
    return { sx, sy, x, y, shift: e.shiftKey };
  }

  _bind() {
    const c = this.canvas;
    c.addEventListener("wheel", (e) => {
      e.preventDefault();
      const p = this._event(e);
      const dy = e.deltaMode === 1 ? e.deltaY * 16 : e.deltaY;
      this.zoomAt(p.sx, p.sy, Math.exp(-dy * 0.0015));
    }, { passive: false });
    let down = null;
    c.addEventListener("pointerdown", (e) => {
      if (e.button !== 0) return;
      const p = this._event(e);
      const drag = this.onDragStart ? this.onDragStart(p) : null;
      down = { p, cx: this.cx, cy: this.cy, moved: false, drag };
      c.setPointerCapture(e.pointerId);
    });
    c.addEventListener("pointermove", (e) => {
      const p = this._event(e);
      if (down) {
        const dx = p.sx - down.p.sx, dy = p.sy - down.p.sy;
        if (!down.moved && Math.hypot(dx, dy) > 3) down.moved = true;
        if (down.moved) {
          if (down.drag) { down.drag.move(p); }
          else {
            this._moved = true;
            const f = this.flipY ? -1 : 1;
            this.cx = down.cx - dx / this.scale; this.cy = down.cy - f * dy / this.scale;
            this.redraw();
          }
        }
      }
      if (this.onHover) this.onHover(p);
    });
    c.addEventListener("pointerup", (e) => {
      if (!down) return;
      const p = this._event(e);
      const d = down; down = null;
      if (d.drag && d.moved) d.drag.end(p);
      else if (!d.moved && this.onClick) this.onClick(p, e);
    });
    c.addEventListener("dblclick", (e) => { if (this.onDblClick) this.onDblClick(this._event(e)); });
    c.addEventListener("pointerleave", () => { if (this.onHover) this.onHover(null); });
  }

  redraw() {
    if (this._pending) return;
    this._pending = true;
    requestAnimationFrame(() => { this._pending = false; this.draw(); });
  }

  _tile(url) {
    let t = this.tiles.get(url);
    if (!t) {
      const img = new Image();
      t = { img, ok: false };
      img.onload = () => { t.ok = true; this.redraw(); };
      img.onerror = () => { t.failed = true; };
      img.src = url;
      this.tiles.set(url, t);
      if (this.tiles.size > 1500) {  // forget the oldest tiles
        for (const k of this.tiles.keys()) { this.tiles.delete(k); if (this.tiles.size < 1200) break; }
      }
    } else {  // most recently used last
      this.tiles.delete(url); this.tiles.set(url, t);
    }
    return t;
  }

  draw() {
    const ctx = this.ctx;
    ctx.setTransform(this.dpr, 0, 0, this.dpr, 0, 0);
    ctx.fillStyle = "#20242a";
    ctx.fillRect(0, 0, this.w, this.h);
    for (const layer of this.layers) if (layer.visible !== false) this._drawLayer(layer);
    for (const fn of this.overlays) { ctx.save(); fn(ctx, this); ctx.restore(); }
  }

  _drawLayer(L) {
    const ctx = this.ctx;
    const [a, , c, , e, f] = L.transform;  // north-up only (b = d = 0)
    // screen px per level-0 raster px
    const ppx = this.scale * Math.abs(a);
    const want = Math.min(Math.max(Math.floor(Math.log2(1 / ppx)), 0), L.levels - 1);
    // visible level-0 pixel range
    const [x0, y0] = this.toContent(0, 0), [x1, y1] = this.toContent(this.w, this.h);
    const colA = (Math.min(x0, x1) - c) / a, colB = (Math.max(x0, x1) - c) / a;
    const rows = [(y0 - f) / e, (y1 - f) / e];
    const rowA = Math.min(...rows), rowB = Math.max(...rows);
    ctx.globalAlpha = L.opacity ?? 1;
    ctx.imageSmoothingEnabled = ppx < 2;
    for (let z = L.levels - 1; z >= want; z--) {
      const span = L.tile * 2 ** z;  // level-0 pixels per tile
      const lw = Math.ceil(L.width / 2 ** z), lh = Math.ceil(L.height / 2 ** z);
      const nx = Math.ceil(lw / L.tile), ny = Math.ceil(lh / L.tile);
      const tx0 = Math.max(0, Math.floor(colA / span)), tx1 = Math.min(nx - 1, Math.floor(colB / span));
      const ty0 = Math.max(0, Math.floor(rowA / span)), ty1 = Math.min(ny - 1, Math.floor(rowB / span));
      const fetch = z === want || z === L.levels - 1;
      for (let ty = ty0; ty <= ty1; ty++) {
        for (let tx = tx0; tx <= tx1; tx++) {
          const url = L.url(z, tx, ty);
          const t = fetch ? this._tile(url) : this.tiles.get(url);
          if (!t || !t.ok) continue;
          const w0 = t.img.naturalWidth * 2 ** z, h0 = t.img.naturalHeight * 2 ** z;
          const c0 = tx * span, r0 = ty * span;
          const [sx0, sy0] = this.toScreen(a * c0 + c, e * r0 + f);
          const [sx1, sy1] = this.toScreen(a * (c0 + w0) + c, e * (r0 + h0) + f);
          // overlap by a hair to hide seams
          ctx.drawImage(t.img, Math.min(sx0, sx1) - 0.25, Math.min(sy0, sy1) - 0.25,
            Math.abs(sx1 - sx0) + 0.5, Math.abs(sy1 - sy0) + 0.5);
        }
      }
    }
    ctx.globalAlpha = 1;
  }
}

// Draw GeoJSON-like geometry (coordinates in content units) on a view.
export function drawGeometry(ctx, view, geom, style = {}) {
  if (!geom) return;
  const { stroke = "#ffd400", fill = "rgba(255,212,0,0.25)", width = 2, radius = 4, dash = null } = style;
  ctx.strokeStyle = stroke; ctx.fillStyle = fill; ctx.lineWidth = width;
  ctx.setLineDash(dash || []);
  const path = (ring) => {
    ring.forEach(([x, y], i) => {
      const [sx, sy] = view.toScreen(x, y);
      if (i === 0) ctx.moveTo(sx, sy); else ctx.lineTo(sx, sy);
    });
  };
  const point = ([x, y]) => {
    const [sx, sy] = view.toScreen(x, y);
    ctx.beginPath(); ctx.arc(sx, sy, radius, 0, 2 * Math.PI); ctx.fill(); ctx.stroke();
  };
  const t = geom.type, k = geom.coordinates;
  if (t === "Point") point(k);
  else if (t === "MultiPoint") k.forEach(point);
  else if (t === "LineString" || t === "MultiLineString") {
    ctx.beginPath();
    (t === "LineString" ? [k] : k).forEach(path);
    ctx.stroke();
  } else if (t === "Polygon" || t === "MultiPolygon") {
    ctx.beginPath();
    (t === "Polygon" ? [k] : k).forEach((poly) => poly.forEach((ring) => { path(ring); ctx.closePath(); }));
    ctx.fill("evenodd"); ctx.stroke();
  } else if (t === "GeometryCollection") {
    geom.geometries.forEach((g) => drawGeometry(ctx, view, g, style));
  }
  ctx.setLineDash([]);
}
