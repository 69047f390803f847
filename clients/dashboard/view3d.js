// The 3D view: a part (triangles), tool-paths and boundary loops (coloured lines), orbit and
// zoom, and picking a surface point under the pointer. WebGL 1 with a few lines of matrix code,
// so it runs from the daemon's own files with nothing fetched from elsewhere.
"use strict";

const M4 = {
  perspective(fovy, aspect, near, far) {
    const f = 1 / Math.tan(fovy / 2), nf = 1 / (near - far);
    return new Float32Array([f / aspect, 0, 0, 0, 0, f, 0, 0, 0, 0, (far + near) * nf, -1,
                             0, 0, 2 * far * near * nf, 0]);
  },
  lookAt(eye, at, up) {
    const z = V3.norm(V3.sub(eye, at)), x = V3.norm(V3.cross(up, z)), y = V3.cross(z, x);
    return new Float32Array([x[0], y[0], z[0], 0, x[1], y[1], z[1], 0, x[2], y[2], z[2], 0,
                             -V3.dot(x, eye), -V3.dot(y, eye), -V3.dot(z, eye), 1]);
  },
  mul(a, b) {  // column-major a * b
    const o = new Float32Array(16);
    for (let c = 0; c < 4; c++)
      for (let r = 0; r < 4; r++) {
        let s = 0;
        for (let k = 0; k < 4; k++) s += a[k * 4 + r] * b[c * 4 + k];
        o[c * 4 + r] = s;
      }
    return o;
  },
  // a row-major 4x4 as JSON gives it ([[...], ...]) -> column-major, as WebGL takes it
  fromRows(rows) {
    const o = new Float32Array(16);
    for (let r = 0; r < 4; r++) for (let c = 0; c < 4; c++) o[c * 4 + r] = rows[r][c];
    return o;
  },
  point(m, p) {  // an affine m applied to a point
    return [0, 1, 2].map(r => m[r] * p[0] + m[4 + r] * p[1] + m[8 + r] * p[2] + m[12 + r]);
  },
  apply(m, p) {  // -> clip coordinates [x, y, z, w]
    const o = [0, 0, 0, 0];
    for (let r = 0; r < 4; r++) o[r] = m[r] * p[0] + m[4 + r] * p[1] + m[8 + r] * p[2] + m[12 + r];
    return o;
  },
};

const V3 = {
  sub: (a, b) => [a[0] - b[0], a[1] - b[1], a[2] - b[2]],
  add: (a, b) => [a[0] + b[0], a[1] + b[1], a[2] + b[2]],
  scale: (a, s) => [a[0] * s, a[1] * s, a[2] * s],
  dot: (a, b) => a[0] * b[0] + a[1] * b[1] + a[2] * b[2],
  cross: (a, b) => [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]],
  norm(a) { const l = Math.hypot(a[0], a[1], a[2]) || 1; return [a[0] / l, a[1] / l, a[2] / l]; },
};

// Width -> colour: a short viridis-like ramp, so thin and wide beads read apart at a glance.
const RAMP = [[0.27, 0.00, 0.33], [0.23, 0.32, 0.55], [0.13, 0.57, 0.55], [0.37, 0.79, 0.38],
              [0.99, 0.91, 0.14]];
function rampColour(t) {
  t = Math.min(1, Math.max(0, t)) * (RAMP.length - 1);
  const i = Math.min(RAMP.length - 2, Math.floor(t)), f = t - i, a = RAMP[i], b = RAMP[i + 1];
  return [a[0] + (b[0] - a[0]) * f, a[1] + (b[1] - a[1]) * f, a[2] + (b[2] - a[2]) * f];
}

const MESH_VS = `attribute vec3 p; attribute vec3 n; attribute vec3 c; uniform mat4 mvp;
varying vec3 vn; varying vec3 vc; void main() { vn = n; vc = c; gl_Position = mvp * vec4(p, 1.0); }`;
// tinted: the mesh's own colours (a deviation map), shaded; else the part's greys
const MESH_FS = `precision mediump float; varying vec3 vn; varying vec3 vc; uniform vec3 light;
uniform float tinted; void main() { float d = abs(dot(normalize(vn), light));
  vec3 grey = vec3(0.35, 0.39, 0.45) + vec3(0.45, 0.45, 0.42) * d;
  gl_FragColor = vec4(mix(grey, vc * (0.45 + 0.55 * d), tinted), 1.0); }`;
const LINE_VS = `attribute vec3 p; attribute vec3 c; uniform mat4 mvp; uniform float size;
varying vec3 vc; void main() { vc = c; gl_Position = mvp * vec4(p, 1.0); gl_PointSize = size; }`;
const LINE_FS = `precision mediump float; varying vec3 vc; void main() { gl_FragColor = vec4(vc, 1.0); }`;

class View3D {
  constructor(canvas) {
    this.canvas = canvas;
    const gl = canvas.getContext("webgl", {antialias: true, preserveDrawingBuffer: true});
    this.gl = gl;
    this.ok = !!gl;
    this.mesh = null;           // {positions: Float32Array (9 per triangle), count}
    this.layers = {};           // name -> {buffer, colours, count, mode, size}
    this.yaw = -0.6; this.pitch = 0.75; this.dist = 100; this.target = [0, 0, 0];
    this.onPick = null;         // (point, normal) => void, while picking is on
    // part -> what is drawn: null, the part frame; the job's placement, the platter frame
    // (layers marked frame: "platter" are drawn in that frame as they are, the platter itself)
    this.model = null;
    if (!gl) return;
    this.meshProg = this._program(MESH_VS, MESH_FS);
    this.lineProg = this._program(LINE_VS, LINE_FS);
    gl.enable(gl.DEPTH_TEST);
    this._bindInput();
    new ResizeObserver(() => this.draw()).observe(canvas);
  }

  _program(vs, fs) {
    const gl = this.gl, prog = gl.createProgram();
    for (const [type, src] of [[gl.VERTEX_SHADER, vs], [gl.FRAGMENT_SHADER, fs]]) {
      const s = gl.createShader(type);
      gl.shaderSource(s, src); gl.compileShader(s);
      if (!gl.getShaderParameter(s, gl.COMPILE_STATUS)) throw new Error(gl.getShaderInfoLog(s));
      gl.attachShader(prog, s);
    }
    gl.linkProgram(prog);
    return prog;
  }

  _buffer(data) {
    const gl = this.gl, b = gl.createBuffer();
    gl.bindBuffer(gl.ARRAY_BUFFER, b);
    gl.bufferData(gl.ARRAY_BUFFER, data, gl.STATIC_DRAW);
    return b;
  }

  // -- content ----------------------------------------------------------------------------
  setMesh(positions) {
    const n = positions.length / 9, normals = new Float32Array(positions.length);
    let lo = [Infinity, Infinity, Infinity], hi = [-Infinity, -Infinity, -Infinity];
    for (let t = 0; t < n; t++) {
      const o = t * 9;
      const a = [positions[o], positions[o + 1], positions[o + 2]];
      const e1 = V3.sub([positions[o + 3], positions[o + 4], positions[o + 5]], a);
      const e2 = V3.sub([positions[o + 6], positions[o + 7], positions[o + 8]], a);
      const nn = V3.norm(V3.cross(e1, e2));
      for (let k = 0; k < 3; k++) {
        normals.set(nn, o + 3 * k);
        for (let i = 0; i < 3; i++) {
          const v = positions[o + 3 * k + i];
          if (v < lo[i]) lo[i] = v;
          if (v > hi[i]) hi[i] = v;
        }
      }
    }
    this.mesh = {positions, count: n * 3, lo, hi};
    this.bounds = {lo, hi};
    if (this.gl) {
      this.mesh.pbuf = this._buffer(positions);
      this.mesh.nbuf = this._buffer(normals);
      this.mesh.cbuf = this.mesh.nbuf;   // unused while untinted
    }
    this.fit();
  }

  // A colour [r, g, b] per triangle (in the mesh's triangle order); null: the part's greys.
  setMeshColours(perTriangle) {
    if (!this.mesh) return;
    this.mesh.colours = perTriangle;
    if (perTriangle && this.gl) {
      const n = this.mesh.count / 3, c = new Float32Array(n * 9);
      for (let t = 0; t < Math.min(n, perTriangle.length); t++)
        for (let k = 0; k < 3; k++) c.set(perTriangle[t], t * 9 + 3 * k);
      this.mesh.cbuf = this._buffer(c);
    }
    this.draw();
  }

  clearMesh() { this.mesh = null; this.bounds = null; this.layers = {}; this.model = null; this.draw(); }

  // The starting view (three-quarter, from above), or straight down onto the part ("top").
  look(kind = "fit") {
    this.yaw = -0.6;
    this.pitch = kind === "top" ? 1.55 : 0.75;
    this.fit();
  }

  fit() {
    const b = this.mesh || this.bounds;
    if (!b) return;
    let {lo, hi} = b;
    if (this.model) {   // the part's box as placed: its corners moved, boxed again
      const m = this.model, corners = [0, 1, 2, 3, 4, 5, 6, 7].map(k =>
        M4.point(m, [k & 1 ? hi[0] : lo[0], k & 2 ? hi[1] : lo[1], k & 4 ? hi[2] : lo[2]]));
      lo = [0, 1, 2].map(i => Math.min(...corners.map(c => c[i])));
      hi = [0, 1, 2].map(i => Math.max(...corners.map(c => c[i])));
    }
    this.target = V3.scale(V3.add(lo, hi), 0.5);
    this.dist = Math.max(1, Math.hypot(hi[0] - lo[0], hi[1] - lo[1], hi[2] - lo[2])) * 1.15;
    this.draw();
  }

  // lines: list of polylines [[x,y,z], ...]; colours: per polyline a per-point list of [r,g,b]
  // over: drawn after everything else, never hidden (a boundary above the beads in top view)
  // frame "platter": the points are in the platter frame, drawn only while the view shows it
  setLines(name, polylines, colours, {closed = false, points = false, size = 6, over = false, frame = "part"} = {}) {
    const pos = [], col = [];
    polylines.forEach((line, li) => {
      const n = line.length, segs = closed ? n : n - 1;
      if (points) {
        line.forEach((p, i) => { pos.push(...p); col.push(...colours[li][i]); });
        return;
      }
      for (let i = 0; i < segs; i++) {
        const j = (i + 1) % n;
        pos.push(...line[i], ...line[j]);
        col.push(...colours[li][i], ...colours[li][j]);
      }
    });
    if (!pos.length) { delete this.layers[name]; this.draw(); return; }
    const layer = {count: pos.length / 3, points, size, over, frame};
    if (this.gl) {
      layer.pbuf = this._buffer(new Float32Array(pos));
      layer.cbuf = this._buffer(new Float32Array(col));
    }
    this.layers[name] = layer;
    this.draw();
  }

  clearLines(name) { delete this.layers[name]; this.draw(); }

  // Tool-paths coloured by extrusion width; returns the width range for the legend.
  setToolpath(toolpath) {
    let wmin = Infinity, wmax = -Infinity;
    for (const path of toolpath.paths)
      for (const w of path.widths) { if (w < wmin) wmin = w; if (w > wmax) wmax = w; }
    const span = wmax - wmin;   // 0: one width (a G-code job's replay): the ramp's middle
    // Lifted a hair along the normal, so beads stay visible over the surface they lie on.
    const lines = toolpath.paths.map(p => p.points.map((q, i) => V3.add(q, V3.scale(p.normals[i], 0.05))));
    const colours = toolpath.paths.map(p => p.widths.map(w => rampColour(span ? (w - wmin) / span : 0.5)));
    this.setLines("toolpath", lines, colours);
    if (!this.mesh) {   // a G-code job: no part to fit the view to, the paths are the picture
      const lo = [Infinity, Infinity, Infinity], hi = [-Infinity, -Infinity, -Infinity];
      for (const line of lines) for (const q of line) for (let i = 0; i < 3; i++) {
        if (q[i] < lo[i]) lo[i] = q[i];
        if (q[i] > hi[i]) hi[i] = q[i];
      }
      if (isFinite(lo[0])) { this.bounds = {lo, hi}; this.fit(); }
    }
    return {min: wmin, max: wmax};
  }

  // What is printed so far, drawn over the paths in white: the replayed G-code's points (each
  // with its file line) up to the line the printer has acknowledged.
  setPrinted(replay, line) {
    const lines = [];
    for (const p of replay.paths) {
      if (p.lines[0] > line) break;
      let n = p.lines.length;
      if (p.lines[n - 1] > line) { n = 1; while (n < p.lines.length && p.lines[n] <= line) n++; }
      if (n > 1) lines.push(p.points.slice(0, n).map((q, i) => V3.add(q, V3.scale(p.normals[i], 0.12))));
    }
    this.setLines("printed", lines, lines.map(l => l.map(() => [0.95, 0.95, 0.95])));
    return lines.reduce((k, l) => k + l.length, 0);
  }

  // The platter (frame P: its centre on its top surface, z up the B axis) as a wire disc, and
  // the part drawn where the placement (part -> P, a row-major 4x4) puts it; on false, the
  // part frame again, without the platter. The view is fitted to the part, not the platter.
  setPlatter(platter, placement, on = true) {
    this.model = on && placement ? M4.fromRows(placement) : null;
    if (!on || !platter) { delete this.layers.platter; delete this.layers["platter-axis"]; this.fit(); return; }
    const r = platter.diameter / 2, t = platter.thickness, n = 72, lines = [];
    const ring = (rad, z) => Array.from({length: n + 1}, (_, i) =>
      [rad * Math.cos(2 * Math.PI * i / n), rad * Math.sin(2 * Math.PI * i / n), z]);
    lines.push(ring(r, 0), ring(r, -t), ring(r * 2 / 3, 0), ring(r / 3, 0));
    for (let k = 0; k < 12; k++) {   // its side, and a mark every 30° (the B angle reads off them)
      const a = 2 * Math.PI * k / 12, c = Math.cos(a), s = Math.sin(a);
      lines.push([[r * c, r * s, 0], [r * c, r * s, -t]]);
      if (k % 3 === 0) lines.push([[0, 0, 0], [r * c, r * s, 0]]);
    }
    // violet: apart from the part's greys, the width ramp and the boundary colours
    const colours = lines.map((l, i) => l.map(() => i < 4 ? [0.65, 0.52, 0.88] : [0.45, 0.38, 0.6]));
    this.setLines("platter", lines, colours, {frame: "platter"});
    // the B axis, through the part (drawn over it): where the part turns about
    this.setLines("platter-axis", [[[0, 0, -t], [0, 0, r * 1.2]]], [[[0.9, 0.75, 0.3], [0.9, 0.75, 0.3]]],
                  {frame: "platter", over: true});
    this.fit();
  }

  // Pan: the target moves in the view plane, a pixel of drag a pixel of picture.
  pan(dx, dy) {
    const fwd = V3.norm(V3.sub(this.target, this.eye()));
    const right = V3.norm(V3.cross(fwd, [0, 0, 1])), up = V3.cross(right, fwd);
    const perPixel = 2 * this.dist * Math.tan(0.4) / (this.canvas.clientHeight || 1);
    this.target = V3.add(this.target, V3.add(V3.scale(right, -dx * perPixel), V3.scale(up, dy * perPixel)));
    this.draw();
  }

  // -- camera -----------------------------------------------------------------------------
  eye() {
    const cp = Math.cos(this.pitch);
    return V3.add(this.target, V3.scale([cp * Math.cos(this.yaw), cp * Math.sin(this.yaw),
                                         Math.sin(this.pitch)], this.dist));
  }

  matrices() {
    const w = this.canvas.clientWidth || 1, h = this.canvas.clientHeight || 1;
    const proj = M4.perspective(0.8, w / h, this.dist / 100, this.dist * 10);
    const view = M4.lookAt(this.eye(), this.target, [0, 0, 1]);
    return {mvp: M4.mul(proj, view), w, h};
  }

  // A part-frame point -> CSS pixels in the canvas (null when behind the eye).
  // frame "platter": p is in the platter frame (as the platter is drawn)
  project(p, frame = "part") {
    const {mvp, w, h} = this.matrices();
    const c = M4.apply(mvp, this.model && frame !== "platter" ? M4.point(this.model, p) : p);
    if (c[3] <= 0) return null;
    return {x: (c[0] / c[3] + 1) / 2 * w, y: (1 - c[1] / c[3]) / 2 * h};
  }

  // The surface point under CSS pixel (x, y).
  pick(x, y) {
    if (!this.mesh) return null;
    const {w, h} = this.matrices();
    const eye = this.eye(), fwd = V3.norm(V3.sub(this.target, eye));
    const right = V3.norm(V3.cross(fwd, [0, 0, 1])), up = V3.cross(right, fwd);
    const t = Math.tan(0.4), nx = (2 * x / w - 1) * t * (w / h), ny = (1 - 2 * y / h) * t;
    return this.cast(eye, V3.norm(V3.add(fwd, V3.add(V3.scale(right, nx), V3.scale(up, ny)))));
  }

  // A straight segment between two surface points, laid onto the surface (for showing loops
  // as they will be cut, not as chords through the part): each step cast back along the normal.
  drape(a, b, na, nb, steps = 12) {
    const out = [a], n = V3.norm(V3.add(na, nb)), lift = this.dist;
    for (let i = 1; i < steps; i++) {
      const p = V3.add(a, V3.scale(V3.sub(b, a), i / steps));
      const hit = this.cast(V3.add(p, V3.scale(n, lift)), V3.scale(n, -1));
      out.push(hit ? hit.point : p);
    }
    out.push(b);
    return out;
  }

  // Nearest ray-triangle hit (Moller-Trumbore) from eye along unit dir: {point, normal} or null.
  cast(eye, dir) {
    const P = this.mesh.positions, n = P.length / 9;
    let best = Infinity, bestTri = -1;
    for (let i = 0; i < n; i++) {
      const o = i * 9;
      const e1x = P[o + 3] - P[o], e1y = P[o + 4] - P[o + 1], e1z = P[o + 5] - P[o + 2];
      const e2x = P[o + 6] - P[o], e2y = P[o + 7] - P[o + 1], e2z = P[o + 8] - P[o + 2];
      const px = dir[1] * e2z - dir[2] * e2y, py = dir[2] * e2x - dir[0] * e2z,
            pz = dir[0] * e2y - dir[1] * e2x;
      const det = e1x * px + e1y * py + e1z * pz;
      if (Math.abs(det) < 1e-12) continue;
      const inv = 1 / det, tx = eye[0] - P[o], ty = eye[1] - P[o + 1], tz = eye[2] - P[o + 2];
      const u = (tx * px + ty * py + tz * pz) * inv;
      if (u < 0 || u > 1) continue;
      const qx = ty * e1z - tz * e1y, qy = tz * e1x - tx * e1z, qz = tx * e1y - ty * e1x;
      const v = (dir[0] * qx + dir[1] * qy + dir[2] * qz) * inv;
      if (v < 0 || u + v > 1) continue;
      const d = (e2x * qx + e2y * qy + e2z * qz) * inv;
      if (d > 0 && d < best) { best = d; bestTri = i; }
    }
    if (bestTri < 0) return null;
    const o = bestTri * 9;
    const normal = V3.norm(V3.cross([P[o + 3] - P[o], P[o + 4] - P[o + 1], P[o + 5] - P[o + 2]],
                                    [P[o + 6] - P[o], P[o + 7] - P[o + 1], P[o + 8] - P[o + 2]]));
    // Facing the ray, so it points out of the side that was hit.
    return {point: V3.add(eye, V3.scale(dir, best)), normal: V3.dot(normal, dir) > 0 ? V3.scale(normal, -1) : normal};
  }

  // -- input ------------------------------------------------------------------------------
  _bindInput() {
    const c = this.canvas, pointers = new Map();
    let moved = 0, pinch = null, panning = false;
    c.addEventListener("pointerdown", e => {
      c.setPointerCapture(e.pointerId);
      pointers.set(e.pointerId, [e.clientX, e.clientY]);
      moved = 0;
      // right or middle button, or shift held: pan instead of orbit
      panning = e.button === 1 || e.button === 2 || e.shiftKey;
      if (pointers.size === 2) {
        const [a, b] = [...pointers.values()];
        pinch = {d: Math.hypot(a[0] - b[0], a[1] - b[1]), dist: this.dist,
                 mid: [(a[0] + b[0]) / 2, (a[1] + b[1]) / 2]};
      }
    });
    c.addEventListener("contextmenu", e => e.preventDefault());
    c.addEventListener("pointermove", e => {
      const last = pointers.get(e.pointerId);
      if (!last) return;
      const dx = e.clientX - last[0], dy = e.clientY - last[1];
      pointers.set(e.pointerId, [e.clientX, e.clientY]);
      moved += Math.abs(dx) + Math.abs(dy);
      if (pointers.size === 2 && pinch) {   // two fingers: pinch zooms, moving both pans
        const [a, b] = [...pointers.values()];
        this.dist = pinch.dist * pinch.d / Math.max(1, Math.hypot(a[0] - b[0], a[1] - b[1]));
        const mid = [(a[0] + b[0]) / 2, (a[1] + b[1]) / 2];
        this.pan(mid[0] - pinch.mid[0], mid[1] - pinch.mid[1]);
        pinch.mid = mid;
      } else if (pointers.size === 1 && panning) {
        this.pan(dx, dy);
      } else if (pointers.size === 1) {
        this.yaw -= dx * 0.01;
        this.pitch = Math.min(1.55, Math.max(-1.55, this.pitch + dy * 0.01));
      }
      this.draw();
    });
    const up = e => {
      const wasClick = pointers.size === 1 && moved < 4;
      pointers.delete(e.pointerId);
      if (pointers.size < 2) pinch = null;
      if (wasClick && e.type === "pointerup" && this.onPick) {
        const r = c.getBoundingClientRect(), hit = this.pick(e.clientX - r.left, e.clientY - r.top);
        if (hit) this.onPick(hit.point, hit.normal);
      }
    };
    c.addEventListener("pointerup", up);
    c.addEventListener("pointercancel", up);
    c.addEventListener("wheel", e => {
      e.preventDefault();
      this.dist *= Math.exp(e.deltaY * 0.001);
      this.draw();
    }, {passive: false});
  }

  // -- drawing ----------------------------------------------------------------------------
  draw() {
    if (!this.gl || this._queued) return;
    this._queued = true;
    requestAnimationFrame(() => { this._queued = false; this._render(); });
  }

  _render() {
    const gl = this.gl, c = this.canvas, dpr = window.devicePixelRatio || 1;
    const w = Math.max(1, Math.round(c.clientWidth * dpr)), h = Math.max(1, Math.round(c.clientHeight * dpr));
    if (c.width !== w || c.height !== h) { c.width = w; c.height = h; }
    gl.viewport(0, 0, w, h);
    gl.clearColor(0.09, 0.10, 0.12, 1);
    gl.clear(gl.COLOR_BUFFER_BIT | gl.DEPTH_BUFFER_BIT);
    const {mvp: frame} = this.matrices();
    const mvp = this.model ? M4.mul(frame, this.model) : frame;   // the part, as placed
    if (this.mesh) {
      const p = this.meshProg;
      gl.useProgram(p);
      gl.uniformMatrix4fv(gl.getUniformLocation(p, "mvp"), false, mvp);
      gl.uniform3fv(gl.getUniformLocation(p, "light"), V3.norm(V3.sub(this.eye(), this.target)));
      this._attr(p, "p", this.mesh.pbuf);
      this._attr(p, "n", this.mesh.nbuf);
      this._attr(p, "c", this.mesh.cbuf);
      gl.uniform1f(gl.getUniformLocation(p, "tinted"), this.mesh.colours ? 1 : 0);
      // Pushed back a little so lines lying on the surface are not hidden in it.
      gl.enable(gl.POLYGON_OFFSET_FILL);
      gl.polygonOffset(1, 1);
      gl.drawArrays(gl.TRIANGLES, 0, this.mesh.count);
      gl.disable(gl.POLYGON_OFFSET_FILL);
    }
    const lp = this.lineProg;
    gl.useProgram(lp);
    const layers = Object.values(this.layers).filter(l => l.frame !== "platter" || this.model);
    for (const layer of [...layers.filter(l => !l.over), ...layers.filter(l => l.over)]) {
      gl.uniformMatrix4fv(gl.getUniformLocation(lp, "mvp"), false, layer.frame === "platter" ? frame : mvp);
      if (layer.over) gl.disable(gl.DEPTH_TEST);
      gl.uniform1f(gl.getUniformLocation(lp, "size"), layer.size * dpr);
      this._attr(lp, "p", layer.pbuf);
      this._attr(lp, "c", layer.cbuf);
      gl.drawArrays(layer.points ? gl.POINTS : gl.LINES, 0, layer.count);
    }
    gl.enable(gl.DEPTH_TEST);
    this.frames = (this.frames || 0) + 1;
  }

  _attr(prog, name, buf) {
    const gl = this.gl, loc = gl.getAttribLocation(prog, name);
    gl.bindBuffer(gl.ARRAY_BUFFER, buf);
    gl.enableVertexAttribArray(loc);
    gl.vertexAttribPointer(loc, 3, gl.FLOAT, false, 0, 0);
  }
}

// STL (binary or ASCII) -> Float32Array of triangle corners, 9 numbers per triangle.
function parseSTL(buffer) {
  const bytes = new Uint8Array(buffer), dv = new DataView(buffer);
  if (bytes.length >= 84) {
    const n = dv.getUint32(80, true);
    if (84 + n * 50 === bytes.length) {
      const out = new Float32Array(n * 9);
      for (let t = 0; t < n; t++)
        for (let k = 0; k < 9; k++) out[t * 9 + k] = dv.getFloat32(84 + t * 50 + 12 + k * 4, true);
      return out;
    }
  }
  const text = new TextDecoder().decode(bytes);
  const nums = [];
  const re = /vertex\s+(\S+)\s+(\S+)\s+(\S+)/g;
  let m;
  while ((m = re.exec(text))) nums.push(+m[1], +m[2], +m[3]);
  if (!nums.length || nums.length % 9) throw new Error("not an STL file (no triangles found)");
  return new Float32Array(nums);
}

window.C5XView = {View3D, parseSTL, rampColour};
