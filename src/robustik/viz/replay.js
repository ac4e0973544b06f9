// robustik replay: draws the runs of one scenario in 3D (WebGL 1), plays them, orbits with the mouse.
// Self-contained: no library, no network. Each <div class="robustik-replay"> holds a canvas, the
// controls and a <script type="application/json"> with the data written by robustik.viz.replay.
(function () {
  "use strict";
  function f32(b64) {
    var s = atob(b64), n = s.length, u = new Uint8Array(n);
    for (var i = 0; i < n; i++) u[i] = s.charCodeAt(i);
    return new Float32Array(u.buffer);
  }
  function mul(a, b) { // column-major 4x4
    var o = new Float32Array(16);
    for (var c = 0; c < 4; c++) for (var r = 0; r < 4; r++) {
      var s = 0; for (var k = 0; k < 4; k++) s += a[k * 4 + r] * b[c * 4 + k]; o[c * 4 + r] = s;
    }
    return o;
  }
  function perspective(fovy, aspect, near, far) {
    var f = 1 / Math.tan(fovy / 2), o = new Float32Array(16);
    o[0] = f / aspect; o[5] = f; o[10] = (far + near) / (near - far); o[11] = -1;
    o[14] = 2 * far * near / (near - far); return o;
  }
  function sub(a, b) { return [a[0] - b[0], a[1] - b[1], a[2] - b[2]]; }
  function cross(a, b) { return [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]]; }
  function norm(a) { var l = Math.hypot(a[0], a[1], a[2]) || 1; return [a[0] / l, a[1] / l, a[2] / l]; }
  function dot(a, b) { return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]; }
  function lookAt(eye, at, up) {
    var z = norm(sub(eye, at)), x = norm(cross(up, z)), y = cross(z, x);
    return new Float32Array([x[0], y[0], z[0], 0, x[1], y[1], z[1], 0, x[2], y[2], z[2], 0,
      -dot(x, eye), -dot(y, eye), -dot(z, eye), 1]);
  }
  function segment(a, b, r) { // a unit cylinder (z in [-0.5, 0.5], radius 1) from a to b, radius r
    var d = sub(b, a), len = Math.hypot(d[0], d[1], d[2]);
    if (len < 1e-6) return null;
    var z = [d[0] / len, d[1] / len, d[2] / len];
    var h = Math.abs(z[0]) < 0.9 ? [1, 0, 0] : [0, 1, 0];
    var x = norm(cross(h, z)), y = cross(z, x);
    return new Float32Array([x[0] * r, x[1] * r, x[2] * r, 0, y[0] * r, y[1] * r, y[2] * r, 0,
      z[0] * len, z[1] * len, z[2] * len, 0, (a[0] + b[0]) / 2, (a[1] + b[1]) / 2, (a[2] + b[2]) / 2, 1]);
  }
  function ball(p, r) {
    return new Float32Array([r, 0, 0, 0, 0, r, 0, 0, 0, 0, r, 0, p[0], p[1], p[2], 1]);
  }
  function cylinderMesh(k) {
    var v = [];
    for (var i = 0; i < k; i++) {
      var a0 = 2 * Math.PI * i / k, a1 = 2 * Math.PI * (i + 1) / k;
      var c0 = Math.cos(a0), s0 = Math.sin(a0), c1 = Math.cos(a1), s1 = Math.sin(a1);
      v.push(c0, s0, -0.5, c0, s0, 0, c1, s1, -0.5, c1, s1, 0, c1, s1, 0.5, c1, s1, 0,
        c0, s0, -0.5, c0, s0, 0, c1, s1, 0.5, c1, s1, 0, c0, s0, 0.5, c0, s0, 0,
        0, 0, 0.5, 0, 0, 1, c0, s0, 0.5, 0, 0, 1, c1, s1, 0.5, 0, 0, 1,
        0, 0, -0.5, 0, 0, -1, c1, s1, -0.5, 0, 0, -1, c0, s0, -0.5, 0, 0, -1);
    }
    return new Float32Array(v);
  }
  function sphereMesh(k) {
    var v = [];
    function p(i, j) {
      var t = Math.PI * i / k, f = 2 * Math.PI * j / k;
      var x = Math.sin(t) * Math.cos(f), y = Math.sin(t) * Math.sin(f), z = Math.cos(t);
      v.push(x, y, z, x, y, z);
    }
    for (var i = 0; i < k; i++) for (var j = 0; j < k; j++) {
      p(i, j); p(i + 1, j); p(i + 1, j + 1); p(i, j); p(i + 1, j + 1); p(i, j + 1);
    }
    return new Float32Array(v);
  }
  var VS = "attribute vec3 p; attribute vec3 n; uniform mat4 mvp; uniform mat4 model;" +
    "varying vec3 vn; void main() { vn = (model * vec4(n, 0.0)).xyz; gl_Position = mvp * model * vec4(p, 1.0); }";
  var FS = "precision mediump float; varying vec3 vn; uniform vec3 color; uniform float lit;" +
    "void main() { vec3 l = normalize(vec3(0.4, -0.5, 0.8)); float d = max(dot(normalize(vn + 1e-6), l), 0.0);" +
    "gl_FragColor = vec4(color * mix(1.0, 0.35 + 0.65 * d, lit), 1.0); }";

  function Replay(root) {
    var data = JSON.parse(root.querySelector("script[type='application/json']").textContent);
    var canvas = root.querySelector("canvas"), self = this;
    this.root = root; this.canvas = canvas; this.data = data; this.frame = 0; this.playing = false;
    this.draws = 0;
    var gl = canvas.getContext("webgl", {preserveDrawingBuffer: true, antialias: true});
    if (!gl) { root.querySelector(".rr-label").textContent = "This browser has no WebGL: no 3D replay."; return; }
    this.gl = gl;
    function shader(type, src) { var s = gl.createShader(type); gl.shaderSource(s, src); gl.compileShader(s); return s; }
    var prog = gl.createProgram();
    gl.attachShader(prog, shader(gl.VERTEX_SHADER, VS)); gl.attachShader(prog, shader(gl.FRAGMENT_SHADER, FS));
    gl.linkProgram(prog); gl.useProgram(prog);
    this.prog = prog;
    this.loc = {p: gl.getAttribLocation(prog, "p"), n: gl.getAttribLocation(prog, "n"),
      mvp: gl.getUniformLocation(prog, "mvp"), model: gl.getUniformLocation(prog, "model"),
      color: gl.getUniformLocation(prog, "color"), lit: gl.getUniformLocation(prog, "lit")};
    function buffer(arr) { var b = gl.createBuffer(); gl.bindBuffer(gl.ARRAY_BUFFER, b); gl.bufferData(gl.ARRAY_BUFFER, arr, gl.STATIC_DRAW); return {b: b, count: arr.length / 6}; }
    this.cyl = buffer(cylinderMesh(16)); this.sph = buffer(sphereMesh(10));
    this.arms = data.arms.map(f32); this.target = f32(data.target); this.axis = f32(data.target_axis);
    this.tips = data.tip_axis.map(f32);
    var path = f32(data.path), lines = [];
    for (var i = 0; i + 5 < path.length; i += 3) lines.push(path[i], path[i + 1], path[i + 2], 0, 0, 1, path[i + 3], path[i + 4], path[i + 5], 0, 0, 1);
    this.path = buffer(new Float32Array(lines));
    var g = [], h = data.half, c = data.centre, z = data.floor, step = h / 5;
    for (var k = -5; k <= 5; k++) {
      g.push(c[0] + k * step, c[1] - h, z, 0, 0, 1, c[0] + k * step, c[1] + h, z, 0, 0, 1);
      g.push(c[0] - h, c[1] + k * step, z, 0, 0, 1, c[0] + h, c[1] + k * step, z, 0, 0, 1);
    }
    this.grid = buffer(new Float32Array(g));
    this.az = -0.9; this.el = 0.45; this.dist = 2.7 * data.half;
    var drag = null;
    canvas.addEventListener("mousedown", function (e) { drag = [e.clientX, e.clientY]; });
    window.addEventListener("mouseup", function () { drag = null; });
    window.addEventListener("mousemove", function (e) {
      if (!drag) return;
      self.az -= (e.clientX - drag[0]) * 0.01;
      self.el = Math.max(-1.5, Math.min(1.5, self.el + (e.clientY - drag[1]) * 0.01));
      drag = [e.clientX, e.clientY]; self.draw();
    });
    canvas.addEventListener("wheel", function (e) {
      e.preventDefault(); self.dist *= Math.exp(e.deltaY * 0.001); self.draw();
    }, {passive: false});
    var slider = root.querySelector(".rr-slider"), button = root.querySelector(".rr-play");
    slider.max = data.frames - 1;
    slider.addEventListener("input", function () { self.frame = +slider.value; self.draw(); });
    button.addEventListener("click", function () { self.toggle(); });
    this.slider = slider; this.button = button;
    this.draw();
  }
  Replay.prototype.toggle = function () {
    var self = this;
    this.playing = !this.playing;
    this.button.textContent = this.playing ? "pause" : "play";
    if (!this.playing) return;
    if (this.frame >= this.data.frames - 1) this.frame = 0;
    var last = performance.now();
    function tick(now) {
      if (!self.playing) return;
      var advance = Math.floor((now - last) * self.data.fps / 1000);
      if (advance > 0) {
        last += advance * 1000 / self.data.fps;
        self.frame = Math.min(self.data.frames - 1, self.frame + advance);
        self.draw();
        if (self.frame >= self.data.frames - 1) { self.toggle(); return; }
      }
      requestAnimationFrame(tick);
    }
    requestAnimationFrame(tick);
  };
  Replay.prototype.draw = function () {
    var gl = this.gl, d = this.data, L = this.loc, f = this.frame, self = this;
    if (!gl) return;
    var w = this.canvas.width, h = this.canvas.height;
    gl.viewport(0, 0, w, h); gl.clearColor(1, 1, 1, 1); gl.enable(gl.DEPTH_TEST);
    gl.clear(gl.COLOR_BUFFER_BIT | gl.DEPTH_BUFFER_BIT);
    var c = d.centre, eye = [c[0] + this.dist * Math.cos(this.el) * Math.cos(this.az),
      c[1] + this.dist * Math.cos(this.el) * Math.sin(this.az), c[2] + this.dist * Math.sin(this.el)];
    var mvp = mul(perspective(0.8, w / h, 0.01 * this.dist, 20 * this.dist), lookAt(eye, c, [0, 0, 1]));
    gl.uniformMatrix4fv(L.mvp, false, mvp);
    function use(buf) {
      gl.bindBuffer(gl.ARRAY_BUFFER, buf.b);
      gl.enableVertexAttribArray(L.p); gl.vertexAttribPointer(L.p, 3, gl.FLOAT, false, 24, 0);
      gl.enableVertexAttribArray(L.n); gl.vertexAttribPointer(L.n, 3, gl.FLOAT, false, 24, 12);
    }
    function solid(buf, model, color) {
      if (!model) return;
      gl.uniformMatrix4fv(L.model, false, model); gl.uniform3fv(L.color, color); gl.uniform1f(L.lit, 1);
      use(buf); gl.drawArrays(gl.TRIANGLES, 0, buf.count);
    }
    var eye4 = new Float32Array([1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1]);
    function lines(buf, color) {
      gl.uniformMatrix4fv(L.model, false, eye4); gl.uniform3fv(L.color, color); gl.uniform1f(L.lit, 0);
      use(buf); gl.drawArrays(gl.LINES, 0, buf.count);
    }
    lines(this.grid, [0.8, 0.8, 0.8]);
    lines(this.path, [0.95, 0.55, 0.55]);
    var P = d.points, r = d.radius;
    function pt(arr, k) { return [arr[3 * k], arr[3 * k + 1], arr[3 * k + 2]]; }
    this.arms.forEach(function (arm, a) {
      var col = d.colors[a], base = f * P;
      for (var k = 0; k + 1 < P; k++) solid(self.cyl, segment(pt(arm, base + k), pt(arm, base + k + 1), r), col);
      for (var k2 = 0; k2 < P; k2++) solid(self.sph, ball(pt(arm, base + k2), 1.5 * r), [0.25, 0.25, 0.3]);
      solid(self.cyl, segment(pt(arm, base + P - 1), pt(self.tips[a], f), 0.4 * r), [0.1, 0.1, 0.1]);
    });
    var goal = pt(this.target, f);
    solid(this.sph, ball(goal, 1.8 * r), [0.9, 0.1, 0.1]);
    solid(this.cyl, segment(goal, pt(this.axis, f), 0.5 * r), [0.9, 0.1, 0.1]);
    this.slider.value = f;
    var label = "t = " + d.time[f].toFixed(2) + " s";
    d.schemes.forEach(function (s, a) { label += "   " + s + ": " + d.error_mm[a][f].toFixed(1) + " mm, " + d.error_deg[a][f].toFixed(1) + " deg"; });
    this.root.querySelector(".rr-label").textContent = label;
    this.canvas.setAttribute("data-frame", String(f));
    this.draws += 1;
    this.canvas.setAttribute("data-draws", String(this.draws));
  };
  window.robustikReplays = [];
  function start() {
    document.querySelectorAll(".robustik-replay").forEach(function (root) { window.robustikReplays.push(new Replay(root)); });
  }
  if (document.readyState === "loading") document.addEventListener("DOMContentLoaded", start); else start();
})();
