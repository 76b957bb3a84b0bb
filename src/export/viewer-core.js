// pericloth viewer core: WebGL 2 drawing of membranes (two-sided) and obstacles, an orbit
// camera and its controls. Shared by the exported viewer (view.html) and the live page; each
// page fills in the data `D` (as src/export/html.rs writes it) and drives the frames.
"use strict";
function periclothView(canvas, D) {
  const gl = canvas.getContext("webgl2", { antialias: true, preserveDrawingBuffer: true, alpha: true });
  if (!gl) return null;
  function decode(s, Type) {
    const bin = atob(s);
    const bytes = new Uint8Array(bin.length);
    for (let i = 0; i < bin.length; i++) bytes[i] = bin.charCodeAt(i);
    return new Type(bytes.buffer);
  }

  // ---- small vector and matrix helpers (column-major 4x4) ----
  const sub = (a, b) => [a[0] - b[0], a[1] - b[1], a[2] - b[2]];
  const add = (a, b) => [a[0] + b[0], a[1] + b[1], a[2] + b[2]];
  const scale = (a, s) => [a[0] * s, a[1] * s, a[2] * s];
  const dot = (a, b) => a[0] * b[0] + a[1] * b[1] + a[2] * b[2];
  const cross = (a, b) => [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]];
  const norm = (a) => { const l = Math.hypot(a[0], a[1], a[2]) || 1; return [a[0] / l, a[1] / l, a[2] / l]; };
  function multiply(a, b) {
    const o = new Float32Array(16);
    for (let c = 0; c < 4; c++)
      for (let r = 0; r < 4; r++) {
        let s = 0;
        for (let k = 0; k < 4; k++) s += a[k * 4 + r] * b[c * 4 + k];
        o[c * 4 + r] = s;
      }
    return o;
  }
  function perspective(fovY, aspect, near, far) {
    const f = 1 / Math.tan(fovY / 2), o = new Float32Array(16);
    o[0] = f / aspect; o[5] = f; o[10] = (far + near) / (near - far); o[11] = -1;
    o[14] = 2 * far * near / (near - far);
    return o;
  }
  function lookAt(eye, target, up) {
    const z = norm(sub(eye, target)), x = norm(cross(up, z)), y = cross(z, x);
    return new Float32Array([x[0], y[0], z[0], 0, x[1], y[1], z[1], 0, x[2], y[2], z[2], 0,
      -dot(x, eye), -dot(y, eye), -dot(z, eye), 1]);
  }
  function rigid(t, q) { // translation, quaternion [x, y, z, w]
    const [x, y, z, w] = q;
    return new Float32Array([
      1 - 2 * (y * y + z * z), 2 * (x * y + z * w), 2 * (x * z - y * w), 0,
      2 * (x * y - z * w), 1 - 2 * (x * x + z * z), 2 * (y * z + x * w), 0,
      2 * (x * z + y * w), 2 * (y * z - x * w), 1 - 2 * (x * x + y * y), 0,
      t[0], t[1], t[2], 1]);
  }
  const IDENTITY = rigid([0, 0, 0], [0, 0, 0, 1]);

  // ---- shaders ----
  const VS = `#version 300 es
  in vec3 aPos; in vec3 aNormal;
  uniform mat4 uViewProj, uModel;
  out vec3 vPos; out vec3 vNormal;
  void main() {
    vec4 w = uModel * vec4(aPos, 1.0);
    vPos = w.xyz; vNormal = mat3(uModel) * aNormal;
    gl_Position = uViewProj * w;
  }`;
  const FS = `#version 300 es
  precision highp float;
  in vec3 vPos; in vec3 vNormal;
  uniform int uMode;            // 0 cloth, 1 obstacle, 2 ground
  uniform vec3 uFront, uBack, uEye, uKey, uFill, uGroundCenter, uGroundU, uGroundV;
  uniform float uSpacing, uHalf;
  out vec4 outColor;
  void main() {
    vec3 n = normalize(vNormal);
    vec3 v = normalize(uEye - vPos);
    vec3 base = uFront;
    float spec = 0.25, shine = 60.0;
    if (uMode == 0) { base = gl_FrontFacing ? uFront : uBack; spec = 0.06; shine = 24.0; }
    if (uMode == 2) {
      vec3 d = vPos - uGroundCenter;
      vec2 g = vec2(dot(d, uGroundU), dot(d, uGroundV)) / uSpacing;
      vec2 w = fwidth(g);
      vec2 line = 1.0 - clamp((abs(fract(g + 0.5) - 0.5) - 0.012) / max(w, 1e-4) + 0.5, 0.0, 1.0);
      float c = max(line.x, line.y) * clamp(1.0 - max(w.x, w.y), 0.0, 1.0);
      base = mix(uFront, uBack, c); spec = 0.0;
    }
    if (dot(n, v) < 0.0) n = -n;
    float key = max(dot(n, uKey), 0.0) + (uMode == 0 ? 0.3 * max(-dot(n, uKey), 0.0) : 0.0), fill = max(dot(n, uFill), 0.0), sky = 0.5 + 0.5 * n.y;
    vec3 ambient = vec3(0.15, 0.17, 0.21) * sky + vec3(0.08, 0.07, 0.06) * (1.0 - sky);
    vec3 light = vec3(1.0, 0.96, 0.9) * key + vec3(0.55, 0.6, 0.7) * 0.3 * fill + ambient;
    vec3 h = normalize(uKey + v);
    vec3 color = base * light + vec3(spec * pow(max(dot(n, h), 0.0), shine));
    vec3 srgb = pow(clamp(color, 0.0, 1.0), vec3(1.0 / 2.2));
    float alpha = 1.0;
    if (uMode == 2) {
      vec3 d = vPos - uGroundCenter;
      float r = max(abs(dot(d, uGroundU)), abs(dot(d, uGroundV))) / uHalf;
      alpha = 1.0 - smoothstep(0.45, 1.0, r);
    }
    outColor = vec4(srgb * alpha, alpha);
  }`;
  function compile(type, src) {
    const s = gl.createShader(type);
    gl.shaderSource(s, src); gl.compileShader(s);
    if (!gl.getShaderParameter(s, gl.COMPILE_STATUS)) throw new Error(gl.getShaderInfoLog(s));
    return s;
  }
  const prog = gl.createProgram();
  gl.attachShader(prog, compile(gl.VERTEX_SHADER, VS));
  gl.attachShader(prog, compile(gl.FRAGMENT_SHADER, FS));
  gl.linkProgram(prog);
  if (!gl.getProgramParameter(prog, gl.LINK_STATUS)) throw new Error(gl.getProgramInfoLog(prog));
  gl.useProgram(prog);
  const U = {};
  for (const name of ["uViewProj", "uModel", "uMode", "uFront", "uBack", "uEye", "uKey", "uFill",
    "uGroundCenter", "uGroundU", "uGroundV", "uSpacing", "uHalf"])
    U[name] = gl.getUniformLocation(prog, name);
  const aPos = gl.getAttribLocation(prog, "aPos"), aNormal = gl.getAttribLocation(prog, "aNormal");

  function mesh(positions, normals, indices, dynamic) {
    const vao = gl.createVertexArray();
    gl.bindVertexArray(vao);
    const pb = gl.createBuffer();
    gl.bindBuffer(gl.ARRAY_BUFFER, pb);
    gl.bufferData(gl.ARRAY_BUFFER, positions, dynamic ? gl.DYNAMIC_DRAW : gl.STATIC_DRAW);
    gl.enableVertexAttribArray(aPos);
    gl.vertexAttribPointer(aPos, 3, gl.FLOAT, false, 0, 0);
    const nb = gl.createBuffer();
    gl.bindBuffer(gl.ARRAY_BUFFER, nb);
    gl.bufferData(gl.ARRAY_BUFFER, normals, dynamic ? gl.DYNAMIC_DRAW : gl.STATIC_DRAW);
    gl.enableVertexAttribArray(aNormal);
    gl.vertexAttribPointer(aNormal, 3, gl.FLOAT, false, 0, 0);
    const ib = gl.createBuffer();
    gl.bindBuffer(gl.ELEMENT_ARRAY_BUFFER, ib);
    gl.bufferData(gl.ELEMENT_ARRAY_BUFFER, indices, gl.STATIC_DRAW);
    gl.bindVertexArray(null);
    return { vao, pb, nb, count: indices.length };
  }

  // ---- the data ----
  const nv = D.vertexCount, nf = D.frameCount;
  const indices = decode(D.indices, Uint32Array);
  const frames = decode(D.positions, Float32Array), current = frames.slice(0, nv * 3);
  const normals = new Float32Array(nv * 3);
  function computeNormals(p) {
    normals.fill(0);
    for (let t = 0; t < indices.length; t += 3) {
      const a = indices[t] * 3, b = indices[t + 1] * 3, c = indices[t + 2] * 3;
      const e1 = [p[b] - p[a], p[b + 1] - p[a + 1], p[b + 2] - p[a + 2]];
      const e2 = [p[c] - p[a], p[c + 1] - p[a + 1], p[c + 2] - p[a + 2]];
      const n = cross(e1, e2);
      for (const i of [a, b, c]) { normals[i] += n[0]; normals[i + 1] += n[1]; normals[i + 2] += n[2]; }
    }
  }
  computeNormals(current);
  const cloth = mesh(current, normals, indices, true);
  const obstacles = D.obstacles.map((o) => {
    const motion = o.motion ? decode(o.motion, Float32Array) : null;
    return {
      kind: o.kind,
      mesh: mesh(decode(o.positions, Float32Array), decode(o.normals, Float32Array),
        decode(o.indices, Uint32Array), false),
      motion,
      placement: motion ? rigid(motion.subarray(0, 3), motion.subarray(3, 7)) : IDENTITY,
      ground: o.ground || null,
    };
  });

  // ---- camera: the scene's, or framing the bounds ----
  const C = D.bounds.center, R = Math.max(D.bounds.radius, 1e-3);
  let home;
  {
    const fov = (D.camera ? D.camera.fov : 40) * Math.PI / 180;
    const eye = D.camera ? D.camera.eye : add(C, scale(norm([0.55, 0.45, 1.0]), R / Math.sin(fov / 2) * 1.02));
    const target = D.camera ? D.camera.target : C;
    const d = sub(eye, target), dist = Math.hypot(d[0], d[1], d[2]);
    home = { target, dist, fov, az: Math.atan2(d[0], d[2]), el: Math.asin(Math.max(-1, Math.min(1, d[1] / dist))) };
  }
  let cam = Object.assign({}, home);
  function eyeOf(c) {
    return add(c.target, scale([Math.cos(c.el) * Math.sin(c.az), Math.sin(c.el), Math.cos(c.el) * Math.cos(c.az)], c.dist));
  }

  // ---- lights as in the PNG renderer: key above left of the camera, fill from the right ----
  function lights(eye, target) {
    const d = norm(sub(eye, target)), h = norm([d[0], 0, d[2]]), side = cross([0, 1, 0], h);
    return {
      key: norm(add(add(scale(h, 0.55), scale(side, 0.55)), [0, 1.1, 0])),
      fill: norm(add(add(scale(h, 0.8), scale(side, -0.7)), [0, 0.4, 0])),
    };
  }

  function resize() {
    const dpr = window.devicePixelRatio || 1;
    const w = Math.max(1, Math.round(canvas.clientWidth * dpr)), h = Math.max(1, Math.round(canvas.clientHeight * dpr));
    if (canvas.width !== w || canvas.height !== h) { canvas.width = w; canvas.height = h; }
  }
  function draw() {
    resize();
    gl.viewport(0, 0, canvas.width, canvas.height);
    gl.clearColor(0, 0, 0, 0);
    gl.clear(gl.COLOR_BUFFER_BIT | gl.DEPTH_BUFFER_BIT);
    gl.enable(gl.DEPTH_TEST);
    gl.disable(gl.CULL_FACE);
    gl.enable(gl.BLEND);
    gl.blendFunc(gl.ONE, gl.ONE_MINUS_SRC_ALPHA);
    const eye = eyeOf(cam), viewProj = viewProjection();
    const L = lights(eye, cam.target);
    gl.uniformMatrix4fv(U.uViewProj, false, viewProj);
    gl.uniform3fv(U.uEye, eye);
    gl.uniform3fv(U.uKey, L.key);
    gl.uniform3fv(U.uFill, L.fill);
    // the ground goes last, blended (it fades out towards its border) and not writing depth
    const order = obstacles.filter((o) => !o.ground).concat(obstacles.filter((o) => o.ground));
    drawCloth();
    for (const o of order) {
      gl.uniformMatrix4fv(U.uModel, false, o.placement);
      if (o.ground) {
        gl.uniform1i(U.uMode, 2);
        gl.uniform3fv(U.uFront, [0.78, 0.78, 0.76]);
        gl.uniform3fv(U.uBack, [0.45, 0.46, 0.47]);
        gl.uniform3fv(U.uGroundCenter, o.ground.center);
        gl.uniform3fv(U.uGroundU, o.ground.u);
        gl.uniform3fv(U.uGroundV, o.ground.v);
        gl.uniform1f(U.uSpacing, D.grid);
        gl.uniform1f(U.uHalf, o.ground.half);
        gl.depthMask(false);
      } else {
        gl.uniform1i(U.uMode, 1);
        gl.uniform3fv(U.uFront, [0.55, 0.56, 0.58]);
        gl.depthMask(true);
      }
      gl.bindVertexArray(o.mesh.vao);
      gl.drawElements(gl.TRIANGLES, o.mesh.count, gl.UNSIGNED_INT, 0);
    }
    gl.depthMask(true);
    gl.bindVertexArray(null);
  }
  function drawCloth() {
    gl.uniformMatrix4fv(U.uModel, false, IDENTITY);
    gl.uniform1i(U.uMode, 0);
    gl.uniform3fv(U.uFront, [0.80, 0.28, 0.07]);
    gl.uniform3fv(U.uBack, [0.10, 0.26, 0.62]);
    gl.bindVertexArray(cloth.vao);
    gl.drawElements(gl.TRIANGLES, cloth.count, gl.UNSIGNED_INT, 0);
  }


  function viewProjection() {
    const eye = eyeOf(cam);
    const near = Math.max(cam.dist * 1e-3, 1e-4), far = cam.dist * 50 + R * 50;
    return multiply(perspective(cam.fov, canvas.width / canvas.height, near, far),
      lookAt(eye, cam.target, Math.abs(Math.cos(cam.el)) < 1e-4 ? [0, 0, -1] : [0, 1, 0]));
  }
  // the membranes' positions (nv * 3 floats)
  function setPositions(p) {
    current.set(p.subarray(0, nv * 3));
    computeNormals(current);
    gl.bindBuffer(gl.ARRAY_BUFFER, cloth.pb);
    gl.bufferSubData(gl.ARRAY_BUFFER, 0, current);
    gl.bindBuffer(gl.ARRAY_BUFFER, cloth.nb);
    gl.bufferSubData(gl.ARRAY_BUFFER, 0, normals);
  }
  // obstacle k at translation t, quaternion q
  function setPlacement(k, t, q) { obstacles[k].placement = rigid(t, q); }
  // the camera ray through the client point (x, y): origin and unit direction
  function ray(x, y) {
    const r = canvas.getBoundingClientRect();
    const nx = 2 * (x - r.left) / r.width - 1, ny = 1 - 2 * (y - r.top) / r.height;
    const eye = eyeOf(cam), f = norm(sub(cam.target, eye));
    const right = norm(cross(f, Math.abs(Math.cos(cam.el)) < 1e-4 ? [0, 0, -1] : [0, 1, 0])), up = cross(right, f);
    const t = Math.tan(cam.fov / 2), aspect = r.width / r.height;
    return { origin: eye, dir: norm(add(f, add(scale(right, nx * t * aspect), scale(up, ny * t)))) };
  }
  // the client point of a world point
  function project(p) {
    const m = viewProjection(), r = canvas.getBoundingClientRect();
    const x = m[0] * p[0] + m[4] * p[1] + m[8] * p[2] + m[12];
    const y = m[1] * p[0] + m[5] * p[1] + m[9] * p[2] + m[13];
    const w = m[3] * p[0] + m[7] * p[1] + m[11] * p[2] + m[15];
    return [r.left + (x / w + 1) / 2 * r.width, r.top + (1 - y / w) / 2 * r.height];
  }
  // orbit (drag), pan (right- or shift-drag), zoom (wheel), home (double-click); `grab(e)`
  // may take a pointer-down first (returning true) and then gets its moves and release
  function attachControls(onChange, grab) {
    let drag = null;
    canvas.addEventListener("contextmenu", (e) => e.preventDefault());
    canvas.addEventListener("pointerdown", (e) => {
      canvas.setPointerCapture(e.pointerId);
      if (grab && e.button === 0 && !e.shiftKey && grab.down(e)) { drag = { grab: true }; return; }
      drag = { x: e.clientX, y: e.clientY, pan: e.button === 2 || e.shiftKey };
    });
    canvas.addEventListener("pointerup", (e) => { if (drag && drag.grab) grab.up(e); drag = null; });
    canvas.addEventListener("pointermove", (e) => {
      if (!drag) return;
      if (drag.grab) { grab.move(e); return; }
      const dx = e.clientX - drag.x, dy = e.clientY - drag.y;
      drag.x = e.clientX; drag.y = e.clientY;
      if (drag.pan) {
        const eye = eyeOf(cam), f = norm(sub(cam.target, eye)), r = norm(cross(f, [0, 1, 0])), u = cross(r, f);
        const s = 2 * cam.dist * Math.tan(cam.fov / 2) / canvas.clientHeight;
        cam.target = add(cam.target, add(scale(r, -dx * s), scale(u, dy * s)));
      } else {
        cam.az -= dx * 0.008;
        cam.el = Math.max(-1.55, Math.min(1.55, cam.el + dy * 0.008));
      }
      onChange();
    });
    canvas.addEventListener("wheel", (e) => {
      cam.dist *= Math.exp(e.deltaY * 0.001);
      e.preventDefault();
      onChange();
    }, { passive: false });
    canvas.addEventListener("dblclick", () => { cam = Object.assign({}, home); onChange(); });
  }
  return {
    nv, nf, indices, frames, current, obstacles, decode, draw, setPositions, setPlacement, ray, project,
    attachControls, sub, add, scale, dot, cross, norm, rigid, eye: () => eyeOf(cam), camera: () => cam,
  };
}
