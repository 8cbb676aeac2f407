/* A small 3-D point view on a 2-D canvas: orthographic projection of a rotation the mouse controls.
   Points are in display units (the fitted sphere has radius 1). Body axes x forward, y right, z down (FRD). */
"use strict";

function View3D(canvas) {
  this.canvas = canvas;
  this.ctx = canvas.getContext("2d");
  this.layers = {};      // name -> {points: [[x,y,z]...], color, size}
  this.visible = {};
  this.zoom = 1.0;
  this.resetView();
  this.dirty = true;
  var self = this, dragging = false, lastX = 0, lastY = 0;
  canvas.addEventListener("mousedown", function (e) { dragging = true; lastX = e.clientX; lastY = e.clientY; });
  window.addEventListener("mouseup", function () { dragging = false; });
  window.addEventListener("mousemove", function (e) {
    if (!dragging) return;
    self.turn((e.clientX - lastX) * 0.01, (e.clientY - lastY) * 0.01);
    lastX = e.clientX; lastY = e.clientY;
  });
  canvas.addEventListener("wheel", function (e) {
    e.preventDefault();
    self.zoom = Math.min(4, Math.max(0.3, self.zoom * (e.deltaY < 0 ? 1.1 : 1 / 1.1)));
    self.dirty = true;
  }, {passive: false});
  canvas.addEventListener("dblclick", function () { self.resetView(); });
  function frame() { if (self.dirty) { self.draw(); self.dirty = false; } window.requestAnimationFrame(frame); }
  window.requestAnimationFrame(frame);
}

View3D.prototype.resetView = function () {
  // start looking from front-right-above, z (down) pointing down the screen
  this.R = [[1, 0, 0], [0, 1, 0], [0, 0, 1]];
  this.R = mul(rotX(-2.1), mul(rotZ(-0.6), this.R));
  this.zoom = 1.0;
  this.dirty = true;
};

/* turn about the screen's vertical (dx) and horizontal (dy) axes */
View3D.prototype.turn = function (dx, dy) {
  this.R = mul(rotX(dy), mul(rotY(dx), this.R));
  this.dirty = true;
};

View3D.prototype.setLayer = function (name, points, color, size) {
  this.layers[name] = {points: points || [], color: color, size: size};
  if (!(name in this.visible)) this.visible[name] = true;
  this.dirty = true;
};

View3D.prototype.show = function (name, on) { this.visible[name] = on; this.dirty = true; };

View3D.prototype.project = function (p) {
  var R = this.R, w = this.canvas.width, h = this.canvas.height, s = 0.36 * Math.min(w, h) * this.zoom;
  var x = R[0][0] * p[0] + R[0][1] * p[1] + R[0][2] * p[2];
  var y = R[1][0] * p[0] + R[1][1] * p[1] + R[1][2] * p[2];
  var z = R[2][0] * p[0] + R[2][1] * p[1] + R[2][2] * p[2];
  return [w / 2 + s * x, h / 2 - s * y, z];
};

View3D.prototype.draw = function () {
  var ctx = this.ctx, w = this.canvas.width, h = this.canvas.height;
  ctx.clearRect(0, 0, w, h);
  ctx.fillStyle = "#0f1720";
  ctx.fillRect(0, 0, w, h);
  this.drawAxes();
  var names = Object.keys(this.layers);
  for (var k = 0; k < names.length; k++) {
    var layer = this.layers[names[k]];
    if (!this.visible[names[k]]) continue;
    var pts = layer.points, size = layer.size;
    for (var i = 0; i < pts.length; i++) {
      var q = this.project(pts[i]);
      var color = typeof layer.color === "function" ? layer.color(i, q[2]) : layer.color;
      ctx.globalAlpha = q[2] > 0 ? 0.45 : 1.0;  // the far side of the sphere is dimmed
      ctx.fillStyle = color;
      ctx.fillRect(q[0] - size / 2, q[1] - size / 2, size, size);
    }
  }
  ctx.globalAlpha = 1.0;
};

View3D.prototype.drawAxes = function () {
  var ctx = this.ctx, o = this.project([0, 0, 0]);
  var axes = [[[1.25, 0, 0], "#e34c3a", "x fwd"], [[0, 1.25, 0], "#4caf50", "y right"], [[0, 0, 1.25], "#3f8fe0", "z down"]];
  ctx.lineWidth = 1.5;
  ctx.font = "12px system-ui, sans-serif";
  for (var i = 0; i < axes.length; i++) {
    var e = this.project(axes[i][0]);
    ctx.strokeStyle = axes[i][1];
    ctx.beginPath(); ctx.moveTo(o[0], o[1]); ctx.lineTo(e[0], e[1]); ctx.stroke();
    ctx.fillStyle = axes[i][1];
    ctx.fillText(axes[i][2], e[0] + 3, e[1] - 3);
  }
  // the unit circle in three planes: the sphere a good calibration lies on
  ctx.strokeStyle = "rgba(200,210,220,0.25)";
  for (var plane = 0; plane < 3; plane++) {
    ctx.beginPath();
    for (var a = 0; a <= 64; a++) {
      var t = a * Math.PI / 32, c = Math.cos(t), s = Math.sin(t);
      var p = plane === 0 ? [c, s, 0] : plane === 1 ? [c, 0, s] : [0, c, s];
      var q = this.project(p);
      if (a === 0) ctx.moveTo(q[0], q[1]); else ctx.lineTo(q[0], q[1]);
    }
    ctx.stroke();
  }
};

function mul(A, B) {
  var C = [[0, 0, 0], [0, 0, 0], [0, 0, 0]];
  for (var i = 0; i < 3; i++) for (var j = 0; j < 3; j++) for (var k = 0; k < 3; k++) C[i][j] += A[i][k] * B[k][j];
  return C;
}
function rotX(a) { var c = Math.cos(a), s = Math.sin(a); return [[1, 0, 0], [0, c, -s], [0, s, c]]; }
function rotY(a) { var c = Math.cos(a), s = Math.sin(a); return [[c, 0, s], [0, 1, 0], [-s, 0, c]]; }
function rotZ(a) { var c = Math.cos(a), s = Math.sin(a); return [[c, -s, 0], [s, c, 0], [0, 0, 1]]; }
