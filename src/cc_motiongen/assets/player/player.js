/* The dance player of report.html (cc_motiongen/report/player.py).
 *
 * Reads the JSON of #cc-player-data: per motion its world joints (int16 base64, x = q * scale
 * + offset, frames x joints x 3) and the fixed camera of the MP4; the bone list (parents), the
 * head joint, fps, duration, the song's beats, bars and phrases. Draws the skeleton on
 * #cc-figure at the time of the <audio> (#cc-audio), or of a silent clock when the page has no
 * music, and the beat timeline with its playhead on #cc-timeline.
 * window.ccPlayer = {seek(t), play(), pause(), select(i), time(), frameAt(t), duration, ...}.
 */
(() => {
  "use strict";
  const data = JSON.parse(document.getElementById("cc-player-data").textContent);
  const figure = document.getElementById("cc-figure");
  const timeline = document.getElementById("cc-timeline");
  const button = document.getElementById("cc-play");
  const seekBar = document.getElementById("cc-seek");
  const timeText = document.getElementById("cc-time");
  const choice = document.getElementById("cc-choice");
  const audio = document.getElementById("cc-audio");
  const INK = { back: "#fafafa", grid: "#c8c8c8", bone: "#212121", trail: "#e53935" };
  const BEAT = "#1e88e5";
  const TRAIL_S = 2.0;
  const D = data.duration;
  const J = data.parents.length;

  function decodeJoints(m) {
    const bytes = Uint8Array.from(atob(m.joints), (c) => c.charCodeAt(0));
    const q = new Int16Array(bytes.buffer);
    const xyz = new Float32Array(q.length);
    for (let i = 0; i < q.length; i++) xyz[i] = q[i] * m.scale + m.offset[i % 3];
    return xyz;
  }

  function projector(cam) {
    const [r, u, f] = cam.basis;
    const e = cam.eye;
    const W = figure.width;
    const H = figure.height;
    return (x, y, z) => {
      const dx = x - e[0];
      const dy = y - e[1];
      const dz = z - e[2];
      const depth = Math.max(dx * f[0] + dy * f[1] + dz * f[2], 1e-3);
      return [
        W / 2 + (cam.focal * (dx * r[0] + dy * r[1] + dz * r[2])) / depth,
        H / 2 - (cam.focal * (dx * u[0] + dy * u[1] + dz * u[2])) / depth,
      ];
    };
  }

  function floorGrid(project, lo, hi) {
    const back = document.createElement("canvas");
    back.width = figure.width;
    back.height = figure.height;
    const ctx = back.getContext("2d");
    ctx.fillStyle = INK.back;
    ctx.fillRect(0, 0, back.width, back.height);
    ctx.strokeStyle = INK.grid;
    ctx.lineWidth = 1;
    ctx.beginPath();
    const a = [Math.floor(lo[0]) - 2, Math.floor(lo[1]) - 2];
    const b = [Math.ceil(hi[0]) + 2, Math.ceil(hi[1]) + 2];
    for (let x = a[0]; x <= b[0] + 1e-9; x += 0.5) line(ctx, project(x, 0, a[1]), project(x, 0, b[1]));
    for (let z = a[1]; z <= b[1] + 1e-9; z += 0.5) line(ctx, project(a[0], 0, z), project(b[0], 0, z));
    ctx.stroke();
    return back;
  }

  function line(ctx, p, q) {
    ctx.moveTo(p[0], p[1]);
    ctx.lineTo(q[0], q[1]);
  }

  function prepare(m) {
    const xyz = decodeJoints(m);
    const project = projector(m.camera);
    const px = new Float32Array(m.frames * J * 2);
    for (let i = 0; i < m.frames * J; i++) {
      const p = project(xyz[3 * i], xyz[3 * i + 1], xyz[3 * i + 2]);
      px[2 * i] = p[0];
      px[2 * i + 1] = p[1];
    }
    const trail = new Float32Array(m.frames * 2);
    const lo = [Infinity, Infinity];
    const hi = [-Infinity, -Infinity];
    for (let f = 0; f < m.frames; f++) {
      const x = xyz[3 * f * J];
      const z = xyz[3 * f * J + 2];
      const p = project(x, 0, z);
      trail[2 * f] = p[0];
      trail[2 * f + 1] = p[1];
      lo[0] = Math.min(lo[0], x);
      lo[1] = Math.min(lo[1], z);
      hi[0] = Math.max(hi[0], x);
      hi[1] = Math.max(hi[1], z);
    }
    return { frames: m.frames, px, trail, background: floorGrid(project, lo, hi) };
  }

  const motions = data.motions.map(prepare);
  let current = 0;

  // The clock: the audio's time, or a silent one (performance.now) when there is no music.
  let silentFrom = 0;
  let silentAt = 0;
  let silentRunning = false;
  const clock = audio
    ? {
        time: () => audio.currentTime,
        playing: () => !audio.paused && !audio.ended,
        play: () => audio.play().catch(() => {}),
        pause: () => audio.pause(),
        seek: (t) => {
          audio.currentTime = t;
        },
      }
    : {
        time: () =>
          silentRunning ? Math.min(D, silentAt + (performance.now() - silentFrom) / 1000) : silentAt,
        playing: () => silentRunning,
        play: () => {
          if (silentAt >= D) silentAt = 0;
          silentFrom = performance.now();
          silentRunning = true;
          kick();
        },
        pause: () => {
          silentAt = clock.time();
          silentRunning = false;
        },
        seek: (t) => {
          silentAt = t;
          silentFrom = performance.now();
        },
      };

  function frameAt(t) {
    const m = motions[current];
    return Math.min(m.frames - 1, Math.max(0, Math.floor(t * data.fps + 1e-6)));
  }

  function lastBeat(t) {
    let last = -Infinity;
    for (const b of data.beats) if (b <= t + 1e-6) last = b;
    return last;
  }

  function drawFigure(t) {
    const m = motions[current];
    const i = frameAt(t);
    const ctx = figure.getContext("2d");
    ctx.drawImage(m.background, 0, 0);
    ctx.lineCap = "round";
    ctx.strokeStyle = INK.trail;
    ctx.lineWidth = 3;
    ctx.beginPath();
    const keep = Math.round(TRAIL_S * data.fps);
    for (let f = Math.max(0, i - keep); f <= i; f++) ctx.lineTo(m.trail[2 * f], m.trail[2 * f + 1]);
    ctx.stroke();
    ctx.strokeStyle = INK.bone;
    ctx.lineWidth = 4;
    ctx.beginPath();
    const px = m.px;
    for (let j = 1; j < J; j++) {
      const a = 2 * (i * J + data.parents[j]);
      const b = 2 * (i * J + j);
      ctx.moveTo(px[a], px[a + 1]);
      ctx.lineTo(px[b], px[b + 1]);
    }
    ctx.stroke();
    const h = 2 * (i * J + data.head);
    ctx.lineWidth = 3;
    ctx.beginPath();
    ctx.arc(px[h], px[h + 1] - 5, 9, 0, 2 * Math.PI);
    ctx.stroke();
    const pulse = Math.max(0, 1 - (t - lastBeat(t)) / 0.25);
    ctx.fillStyle = BEAT;
    ctx.globalAlpha = 0.25 + 0.75 * pulse;
    ctx.beginPath();
    ctx.arc(figure.width - 28, 28, 6 + 8 * pulse, 0, 2 * Math.PI);
    ctx.fill();
    ctx.globalAlpha = 1;
    ctx.fillStyle = INK.bone;
    ctx.font = "13px system-ui, sans-serif";
    ctx.fillText(`${t.toFixed(2)} s  frame ${i}`, 10, 20);
  }

  function drawTimeline(t) {
    const width = Math.max(1, Math.round(timeline.clientWidth || timeline.width));
    if (timeline.width !== width) timeline.width = width;
    const ctx = timeline.getContext("2d");
    const W = timeline.width;
    const H = timeline.height;
    const x = (s) => (s / D) * W;
    ctx.fillStyle = "#ffffff";
    ctx.fillRect(0, 0, W, H);
    data.phrases.forEach(([s, e], k) => {
      ctx.fillStyle = k % 2 ? "#f3f3f3" : "#e8eef6";
      ctx.fillRect(x(s), 0, x(e) - x(s), H);
    });
    ctx.lineWidth = 1;
    for (const b of data.beats) {
      ctx.strokeStyle = b <= t ? BEAT : "#9e9e9e";
      ctx.beginPath();
      line(ctx, [x(b) + 0.5, H * 0.5], [x(b) + 0.5, H]);
      ctx.stroke();
    }
    ctx.lineWidth = 2;
    ctx.strokeStyle = "#424242";
    for (const b of data.bars) {
      ctx.beginPath();
      line(ctx, [x(b), H * 0.15], [x(b), H]);
      ctx.stroke();
    }
    ctx.strokeStyle = "#e53935";
    ctx.beginPath();
    line(ctx, [x(t), 0], [x(t), H]);
    ctx.stroke();
  }

  function render(t) {
    drawFigure(t);
    drawTimeline(t);
    seekBar.value = String(t);
    timeText.textContent = `${t.toFixed(2)} / ${D.toFixed(2)} s`;
    button.textContent = clock.playing() ? "pause" : "play";
  }

  let looping = false;
  function tick() {
    if (!audio && silentRunning && clock.time() >= D) clock.pause();
    render(clock.time());
    if (clock.playing()) requestAnimationFrame(tick);
    else looping = false;
  }
  function kick() {
    if (!looping) {
      looping = true;
      requestAnimationFrame(tick);
    }
  }

  function seek(t) {
    const to = Math.min(D, Math.max(0, Number(t) || 0));
    clock.seek(to);
    render(to);
    return to;
  }

  button.addEventListener("click", () => {
    if (clock.playing()) clock.pause();
    else clock.play();
    render(clock.time());
  });
  seekBar.addEventListener("input", () => seek(seekBar.value));
  const seekFromTimeline = (ev) => {
    if (ev.type === "pointermove" && !ev.buttons) return;
    seek((ev.offsetX / Math.max(1, timeline.clientWidth)) * D);
  };
  timeline.addEventListener("pointerdown", seekFromTimeline);
  timeline.addEventListener("pointermove", seekFromTimeline);
  if (choice) {
    choice.addEventListener("change", () => {
      current = Number(choice.value);
      render(clock.time());
    });
  }
  if (audio) {
    audio.addEventListener("play", kick);
    for (const name of ["pause", "seeked", "ended", "loadedmetadata"]) {
      audio.addEventListener(name, () => render(clock.time()));
    }
  }
  window.addEventListener("resize", () => render(clock.time()));

  window.ccPlayer = {
    seek,
    play: () => clock.play(),
    pause: () => clock.pause(),
    select: (k) => {
      current = Math.min(motions.length - 1, Math.max(0, k));
      if (choice) choice.value = String(current);
      render(clock.time());
    },
    time: () => clock.time(),
    frameAt,
    duration: D,
    fps: data.fps,
    frames: motions.map((m) => m.frames),
    hasAudio: Boolean(audio),
  };
  render(0);
})();
