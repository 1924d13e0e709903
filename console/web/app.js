// vca-console page: live view, masks, prompts, commands, status. Plain JS, no framework.
//
// Coordinates: the canvas's backing store is exactly the frame (canvas.width x canvas.height =
// frame width x height), and the canvas element has no border or padding, so a pointer at
// client (cx, cy) is frame pixel ((cx - rect.left) * W / rect.width, (cy - rect.top) * H /
// rect.height) for any displayed size. Everything is drawn in frame pixels.
//
// window.vcaConsole exposes the state the browser tests and the benchmark read.
'use strict';
(() => {
  const PALETTE = [
    [255, 59, 48], [0, 122, 255], [52, 199, 89], [255, 204, 0], [175, 82, 222], [255, 149, 0],
    [90, 200, 250], [255, 45, 85], [162, 132, 94], [0, 199, 190], [88, 86, 214], [142, 142, 147],
    [255, 105, 180], [128, 128, 0], [0, 128, 128], [210, 105, 30],
  ];
  const RT_STATES = ['init', 'disabled', 'enabling', 'idle', 'executing', 'starved', 'homing',
    'fault', 'e-stop'];
  const ESTOP_SOURCES = ['none', 'operator', 'drive fault', 'feedback lost', 'bus off', 'contact',
    'safety limit', 'internal'];
  const ROLES = ['tracker', 'policy', 'tracker + policy'];
  const DRAG_MIN_CSS_PX = 4;
  const MASK_ALPHA = 115;

  const $ = (id) => document.getElementById(id);
  const canvas = $('view');
  const ctx = canvas.getContext('2d');
  const overlay = document.createElement('canvas');
  const octx = overlay.getContext('2d');

  const st = {
    ws: null, connected: false, hello: null, authorised: false,
    classes: 4, selected: 0, camera: null,
    pending: null, decoding: false, // newest undecoded frame
    bitmap: null, meta: null, // decoded, waiting to be drawn
    shown: null, // meta of the frame on screen (prompts carry its stamp)
    masks: null, maskLabels: [],
    prompts: [], // per class: {points: [], box: null}
    drag: null, status: null, health: null, components: [], counters: {},
    operatorPresent: false, dirty: false,
  };
  const hooks = {
    shown: null, framesPainted: 0, paintLatenciesMs: [], promptWallMs: [], acks: [], refusals: [],
    masksDrawn: 0, banners: [], lastMasksStamp: null,
  };
  window.vcaConsole = hooks;

  const wallMs = (perfMs) => performance.timeOrigin + perfMs;
  const stampMs = (s) => s.sec * 1e3 + s.nanosec / 1e6;

  // ---- connection ----
  function connect() {
    const ws = new WebSocket(`${location.protocol === 'https:' ? 'wss' : 'ws'}://${location.host}/ws`);
    ws.binaryType = 'arraybuffer';
    st.ws = ws;
    ws.onopen = () => { st.connected = true; renderBanners(); };
    ws.onclose = () => {
      st.connected = false; st.ws = null; renderBanners();
      setTimeout(connect, 1000);
    };
    ws.onmessage = (ev) => {
      if (typeof ev.data === 'string') onText(JSON.parse(ev.data));
      else onFrame(ev.data);
    };
  }
  function send(obj) {
    if (st.ws && st.ws.readyState === WebSocket.OPEN) { st.ws.send(JSON.stringify(obj)); return true; }
    toast('not connected: nothing sent', true);
    return false;
  }
  // Operator presence: a few times a second while the page is visible. The console turns it
  // into rt-core's heartbeat; when this page closes or hides, rt-core holds.
  setInterval(() => {
    if (st.connected && document.visibilityState === 'visible') send({ t: 'presence' });
  }, 200);

  function onText(m) {
    switch (m.t) {
      case 'hello': onHello(m); break;
      case 'masks': onMasks(m.msg); break;
      case 'status': st.status = m.msg; renderStatus(); renderBanners(); break;
      case 'health': st.health = m.msg; renderHealth(); renderBanners(); break;
      case 'components':
        st.components = m.list; st.counters = m.counters; st.operatorPresent = m.operator_present;
        renderComponents(); renderBanners(); break;
      case 'ack': hooks.acks.push(m.what); break;
      case 'refused': hooks.refusals.push(m); toast(`refused (${m.what}): ${m.reason}`, true); break;
    }
  }

  function onHello(m) {
    st.hello = m; st.authorised = m.authorised; st.classes = m.classes;
    const sel = $('camera');
    sel.innerHTML = '';
    for (const c of m.cameras) sel.add(new Option(c, c));
    st.camera = m.cameras[0];
    while (st.prompts.length < st.classes) st.prompts.push({ points: [], box: null });
    $('nclasses').textContent = Math.min(st.classes, 9);
    buildClassButtons();
    renderBanners();
  }

  // ---- frames ----
  function onFrame(buf) {
    const n = new DataView(buf).getUint32(0, true);
    const meta = JSON.parse(new TextDecoder().decode(new Uint8Array(buf, 4, n)));
    meta.arrivedMs = wallMs(performance.now());
    const blob = new Blob([new Uint8Array(buf, 4 + n)], { type: meta.mime });
    st.pending = { meta, blob };
    if (!st.decoding) decodeNext();
  }
  async function decodeNext() {
    const p = st.pending;
    if (!p) return;
    st.pending = null; st.decoding = true;
    try {
      const bmp = await createImageBitmap(p.blob);
      if (st.bitmap) st.bitmap.close();
      st.bitmap = bmp; st.meta = p.meta; st.newFrame = true;
      schedule();
    } catch (e) {
      console.warn('frame not decoded', e);
    }
    st.decoding = false;
    if (st.pending) decodeNext();
  }

  function fitCanvas() {
    const stage = $('stage');
    const W = canvas.width, H = canvas.height;
    const avail = stage.getBoundingClientRect();
    const scale = Math.max(0.05, Math.min(avail.width / W, avail.height / H));
    canvas.style.width = `${W * scale}px`;
    canvas.style.height = `${H * scale}px`;
  }
  window.addEventListener('resize', () => { fitCanvas(); schedule(); });

  function schedule() {
    if (!st.dirty) { st.dirty = true; requestAnimationFrame(draw); }
  }

  function draw(now) {
    st.dirty = false;
    if (st.bitmap && st.newFrame) {
      const m = st.meta;
      if (canvas.width !== m.width || canvas.height !== m.height) {
        canvas.width = m.width; canvas.height = m.height; fitCanvas();
      }
      st.shown = m; st.newFrame = false;
      hooks.shown = { camera: m.camera, sec: m.sec, nanosec: m.nanosec, width: m.width, height: m.height };
      hooks.framesPainted++;
      const lat = wallMs(now) - stampMs(m);
      hooks.paintLatenciesMs.push(lat);
      if (hooks.paintLatenciesMs.length > 5000) hooks.paintLatenciesMs.shift();
      $('frame-info').textContent = `${m.width}x${m.height} · ${m.camera} · frame to paint ${lat.toFixed(1)} ms`;
    }
    if (st.bitmap) ctx.drawImage(st.bitmap, 0, 0);
    else { ctx.fillStyle = '#000'; ctx.fillRect(0, 0, canvas.width, canvas.height); }
    // Masks are at frame size; scaled anyway, should a tracker send another size.
    if (st.masks) ctx.drawImage(overlay, 0, 0, canvas.width, canvas.height);
    drawLabels();
    drawMarkers();
    if (st.drag && st.drag.moved) {
      const [x0, y0, x1, y1] = boxOf(st.drag.start, st.drag.end);
      ctx.save(); ctx.setLineDash([6, 4]); ctx.lineWidth = 2; ctx.strokeStyle = css(st.selected);
      ctx.strokeRect(x0, y0, x1 - x0, y1 - y0); ctx.restore();
    }
  }

  // ---- masks ----
  function onMasks(m) {
    if (m.header.frame_id !== st.camera) return;
    const W = m.width, H = m.height;
    if (overlay.width !== W || overlay.height !== H) { overlay.width = W; overlay.height = H; }
    const img = octx.createImageData(W, H);
    const px = new Uint32Array(img.data.buffer);
    const labels = [];
    const little = new Uint8Array(new Uint32Array([1]).buffer)[0] === 1;
    for (const c of m.classes) {
      if (!c.present) continue;
      const [r, g, b] = PALETTE[c.class_id % PALETTE.length];
      const v = little ? ((MASK_ALPHA << 24) | (b << 16) | (g << 8) | r) >>> 0
        : ((r << 24) | (g << 16) | (b << 8) | MASK_ALPHA) >>> 0;
      let pos = 0, minX = W, minY = H, maxX = -1, maxY = -1;
      for (let i = 0; i < c.rle.length; i++) {
        const n = c.rle[i];
        if (i % 2 === 1 && n > 0) {
          px.fill(v, pos, Math.min(pos + n, W * H));
          const y0 = Math.floor(pos / W), y1 = Math.floor((pos + n - 1) / W);
          minY = Math.min(minY, y0); maxY = Math.max(maxY, y1);
          if (y0 === y1) { minX = Math.min(minX, pos % W); maxX = Math.max(maxX, (pos + n - 1) % W); }
          else { minX = 0; maxX = W - 1; }
        }
        pos += n;
      }
      if (maxY >= 0) labels.push({ cls: c.class_id, score: c.score, x: minX, y: minY });
    }
    octx.putImageData(img, 0, 0);
    st.masks = m; st.maskLabels = labels;
    hooks.masksDrawn++; hooks.lastMasksStamp = m.header.stamp;
    schedule();
  }
  function drawLabels() {
    if (!st.masks) return;
    ctx.save();
    ctx.font = 'bold 14px system-ui, sans-serif';
    const sx = canvas.width / overlay.width, sy = canvas.height / overlay.height;
    for (const l of st.maskLabels) {
      const text = `${l.cls + 1}  ${l.score.toFixed(2)}`;
      const w = ctx.measureText(text).width + 8;
      const x = l.x * sx, y = Math.max(0, l.y * sy - 20);
      ctx.fillStyle = css(l.cls); ctx.fillRect(x, y, w, 18);
      ctx.fillStyle = '#000'; ctx.fillText(text, x + 4, y + 14);
    }
    ctx.restore();
  }

  // ---- prompts ----
  function css(cls, a = 1) {
    const [r, g, b] = PALETTE[cls % PALETTE.length];
    return `rgba(${r},${g},${b},${a})`;
  }
  function drawMarkers() {
    ctx.save();
    st.prompts.forEach((p, cls) => {
      if (p.box) {
        const [x0, y0, x1, y1] = p.box;
        ctx.lineWidth = 2; ctx.strokeStyle = css(cls); ctx.strokeRect(x0, y0, x1 - x0, y1 - y0);
      }
      for (const q of p.points) {
        ctx.beginPath(); ctx.arc(q.x, q.y, 7, 0, 2 * Math.PI);
        ctx.fillStyle = css(cls); ctx.fill();
        ctx.lineWidth = 2; ctx.strokeStyle = q.positive ? '#fff' : '#000'; ctx.stroke();
        ctx.beginPath();
        ctx.moveTo(q.x - 4, q.y); ctx.lineTo(q.x + 4, q.y);
        if (q.positive) { ctx.moveTo(q.x, q.y - 4); ctx.lineTo(q.x, q.y + 4); }
        ctx.stroke();
      }
    });
    ctx.restore();
  }

  // Screen (client) coordinates to frame pixels, exact for any displayed size.
  function toFrame(clientX, clientY) {
    const r = canvas.getBoundingClientRect();
    const x = (clientX - r.left) * canvas.width / r.width;
    const y = (clientY - r.top) * canvas.height / r.height;
    return { x: Math.min(canvas.width, Math.max(0, x)), y: Math.min(canvas.height, Math.max(0, y)) };
  }
  function boxOf(a, b) {
    return [Math.min(a.x, b.x), Math.min(a.y, b.y), Math.max(a.x, b.x), Math.max(a.y, b.y)];
  }

  canvas.addEventListener('mousedown', (e) => {
    if (e.button !== 0 || !st.shown) return;
    e.preventDefault();
    st.drag = { start: toFrame(e.clientX, e.clientY), end: null, cx: e.clientX, cy: e.clientY,
      moved: false, shift: e.shiftKey, frame: st.shown };
    st.drag.end = st.drag.start;
  });
  window.addEventListener('mousemove', (e) => {
    if (!st.drag) return;
    st.drag.end = toFrame(e.clientX, e.clientY);
    if (Math.hypot(e.clientX - st.drag.cx, e.clientY - st.drag.cy) >= DRAG_MIN_CSS_PX) st.drag.moved = true;
    schedule();
  });
  window.addEventListener('mouseup', (e) => {
    const d = st.drag;
    if (!d || e.button !== 0) return;
    st.drag = null;
    const cls = st.selected, p = st.prompts[cls];
    if (d.moved) {
      const b = boxOf(d.start, toFrame(e.clientX, e.clientY));
      if (b[2] - b[0] < 1 || b[3] - b[1] < 1) { schedule(); return; }
      p.box = b; p.points = [];
    } else {
      p.points.push({ x: d.start.x, y: d.start.y, positive: !d.shift });
    }
    sendPrompt(cls, p.box ? 'box' : 'points', d.frame, e.timeStamp);
    schedule();
  });
  window.addEventListener('keydown', (e) => {
    if (e.key === 'Escape' && st.drag) { st.drag = null; schedule(); }
  });

  // A prompt carries every point (and the box) placed on the class since its last reset or box:
  // the tracker regenerates the class from the whole prompt, as SAM's interactive refinement.
  function sendPrompt(cls, kind, frame, eventTimeStamp) {
    const p = st.prompts[cls];
    const msg = { t: 'prompt', camera: frame.camera, stamp: { sec: frame.sec, nanosec: frame.nanosec },
      class_id: cls, kind, points: kind === 'reset' ? [] : p.points.map((q) => ({ ...q })) };
    if (kind === 'box') msg.box = p.box;
    if (send(msg)) hooks.promptWallMs.push(wallMs(eventTimeStamp ?? performance.now()));
  }
  function resetClass(cls) {
    const p = st.prompts[cls];
    p.points = []; p.box = null;
    const frame = st.shown ?? { camera: st.camera, sec: 0, nanosec: 0 };
    sendPrompt(cls, 'reset', frame, performance.now());
    schedule();
  }

  function buildClassButtons() {
    const box = $('classes');
    box.innerHTML = '';
    for (let c = 0; c < st.classes; c++) {
      const el = document.createElement('div');
      el.className = 'cls'; el.dataset.cls = c;
      const pick = document.createElement('button');
      // Styles set through the CSSOM: the page's CSP forbids inline style attributes.
      const swatch = document.createElement('span');
      swatch.className = 'swatch'; swatch.style.background = css(c);
      pick.append(swatch, ` class ${c + 1}`);
      pick.onclick = () => selectClass(c);
      const reset = document.createElement('button');
      reset.textContent = 'reset'; reset.title = `reset class ${c + 1} (R when selected)`;
      reset.dataset.reset = c;
      reset.onclick = () => resetClass(c);
      el.append(pick, reset);
      box.append(el);
    }
    selectClass(Math.min(st.selected, st.classes - 1));
  }
  function selectClass(c) {
    st.selected = c;
    for (const el of document.querySelectorAll('.cls')) el.classList.toggle('selected', +el.dataset.cls === c);
    $('sel-name').textContent = c + 1;
  }

  // ---- commands ----
  function command(name, extra = {}) { send({ t: 'command', command: name, ...extra }); }
  $('estop').addEventListener('click', () => command('estop'));
  for (const b of document.querySelectorAll('[data-cmd]')) {
    b.addEventListener('click', () => {
      const c = b.dataset.cmd;
      if (c === 'start_episode') {
        const task = $('task').value.trim();
        if (!task) { toast('enter a task name first', true); return; }
        command(c, { task_name: task });
      } else command(c);
    });
  }
  for (const b of document.querySelectorAll('[data-stop]')) {
    b.addEventListener('click', () => {
      const outcome = b.dataset.stop;
      command('stop_episode', { outcome, failure_category: outcome === 'failure' ? $('failure').value : '' });
    });
  }
  $('select-class').addEventListener('click', () => command('select_class', { class_id: st.selected }));
  // A teleoperated handover lasts while the button or H is held: rt-core relaxes the arm
  // distance for the wrists and tools and records the label. Letting go, or the page losing
  // focus, ends it.
  let handoverHeld = false;
  function handover(on) {
    if (on === handoverHeld) return;
    handoverHeld = on;
    $('handover').classList.toggle('held', on);
    command(on ? 'handover_begin' : 'handover_end');
  }
  $('handover').addEventListener('pointerdown', () => handover(true));
  for (const ev of ['pointerup', 'pointerleave', 'pointercancel']) {
    $('handover').addEventListener(ev, () => handover(false));
  }
  window.addEventListener('blur', () => handover(false));
  $('camera').addEventListener('change', (e) => {
    st.camera = e.target.value; st.masks = null; st.bitmap = null; st.shown = null;
    send({ t: 'view', camera: st.camera }); schedule();
  });

  window.addEventListener('keydown', (e) => {
    const typing = e.target instanceof HTMLInputElement || e.target instanceof HTMLTextAreaElement
      || e.target instanceof HTMLSelectElement;
    if (typing) return;
    if (e.code === 'Space') { e.preventDefault(); if (!e.repeat) command('estop'); return; }
    if (e.ctrlKey || e.metaKey || e.altKey) return;
    if (/^[1-9]$/.test(e.key) && +e.key <= st.classes) { selectClass(+e.key - 1); return; }
    if (e.key === 'r' || e.key === 'R') resetClass(st.selected);
    if ((e.key === 'h' || e.key === 'H') && !e.repeat) handover(true);
  });
  // Space must not also press a focused button (its activation comes on key-up).
  window.addEventListener('keyup', (e) => {
    const typing = e.target instanceof HTMLInputElement || e.target instanceof HTMLTextAreaElement
      || e.target instanceof HTMLSelectElement;
    if (e.code === 'Space' && !typing) e.preventDefault();
    if (e.key === 'h' || e.key === 'H') handover(false);
  });

  // ---- status panels ----
  const fmt = (v, d = 1) => (typeof v === 'number' ? v.toFixed(d) : String(v));
  function rows(table, pairs) {
    table.innerHTML = pairs.map(([k, v, cls]) =>
      `<tr><th>${esc(k)}</th><td class="num ${cls || ''}">${esc(v)}</td></tr>`).join('');
  }
  function esc(s) {
    return String(s).replace(/[&<>"']/g, (c) => ({ '&': '&amp;', '<': '&lt;', '>': '&gt;', '"': '&quot;', "'": '&#39;' }[c]));
  }
  function renderStatus() {
    const s = st.status;
    const state = RT_STATES[s.state] ?? `state ${s.state}`;
    const badge = $('robot-state');
    badge.textContent = `rt-core: ${state}`;
    badge.className = 'badge ' + (s.state >= 7 ? 'bad' : s.state === 5 || s.state <= 2 ? 'warn' : 'ok');
    const l = s.loop_stats, r = s.rejected;
    const rejTotal = Object.values(r).reduce((a, b) => a + b, 0);
    const rejDetail = Object.entries(r).filter(([, v]) => v > 0).map(([k, v]) => `${k} ${v}`).join(', ');
    rows($('rt'), [
      ['state', state, s.state >= 7 ? 'bad' : ''],
      ['e-stop', s.estop_source ? `${ESTOP_SOURCES[s.estop_source] ?? s.estop_source}: ${s.estop_reason}` : 'none', s.estop_source ? 'bad' : ''],
      ['chunk latency', s.chunk_latency_ticks < 0 ? 'no chunk yet' : `${s.chunk_latency_ticks} ticks`],
      ['chunk age', s.chunk_age_ms < 0 ? '-' : `${fmt(s.chunk_age_ms)} ms`],
      ['chunks accepted', s.chunks_accepted],
      ['starvation events', s.starvation_events, s.starvation_events ? 'bad' : ''],
      ['chunks rejected', rejTotal + (rejDetail ? ` (${rejDetail})` : ''), rejTotal ? 'bad' : ''],
      ['limit interventions', s.limit_interventions],
      ['loop period', `target ${fmt(l.period_target_us, 0)} · p50 ${fmt(l.period_p50_us, 0)} · p99 ${fmt(l.period_p99_us, 0)} · max ${fmt(l.period_max_us, 0)} µs`],
      ['loop jitter (p99 / max - target)', `${fmt(l.period_p99_us - l.period_target_us, 0)} / ${fmt(l.period_max_us - l.period_target_us, 0)} µs`],
      ['overruns', l.overruns, l.overruns ? 'bad' : ''],
      ['operator present', s.operator_present ? 'yes' : 'no', s.operator_present ? 'ok' : 'bad'],
      ['ml-worker alive', s.worker_alive ? 'yes' : 'no', s.worker_alive ? 'ok' : 'bad'],
      ...s.buses.map((b) => [`bus ${b.name}`, `${fmt(b.measured_load_percent)} % (cfg ${fmt(b.configured_load_percent)} %) · err ${b.error_frames}${b.bus_off ? ' · BUS OFF' : ''}`, b.bus_off ? 'bad' : '']),
    ]);
    $('joints').innerHTML = '<tr><th>joint</th><th>en</th><th>fault</th><th>sw</th><th>pos</th><th>f.err</th><th>torque ‰</th><th>age ms</th></tr>'
      + s.joints.map((j) => `<tr><td>${esc(j.name)}</td><td class="${j.enabled ? 'ok' : 'bad'}">${j.enabled ? 'on' : 'off'}</td>`
        + `<td class="${j.fault ? 'bad' : ''}">${j.fault ? '0x' + j.fault_code.toString(16).padStart(4, '0') : '-'}</td>`
        + `<td>0x${j.statusword.toString(16).padStart(4, '0')}</td><td class="num">${fmt(j.position, 3)}</td>`
        + `<td class="num">${fmt(j.following_error, 4)}</td><td class="num">${fmt(j.torque_permille, 0)}</td>`
        + `<td class="num">${fmt(j.feedback_age_ms, 1)}</td></tr>`).join('');
  }
  function lat(l) { return l.samples ? `p50 ${fmt(l.p50_ms)} · p99 ${fmt(l.p99_ms)} · max ${fmt(l.max_ms)} ms (${l.samples})` : 'no data'; }
  function renderHealth() {
    const h = st.health;
    rows($('worker'), [
      ['role', ROLES[h.role] ?? h.role],
      ['device', h.device || '-'],
      ['tracker model', h.tracker_model_id || '-'],
      ['policy model', h.policy_model_id || '-'],
      ['tracker latency', lat(h.tracker_latency)],
      ['policy latency', lat(h.policy_latency)],
      ['frames received / dropped', `${h.frames_received} / ${h.frames_dropped}`, h.frames_dropped ? 'bad' : ''],
      ['chunks published', h.chunks_published],
      ['input skew', `${fmt(h.input_skew_ms)} ms`],
      ['policy class', h.selected_class === 255 ? 'none' : h.selected_class + 1],
      ['target queue', (h.queued_classes || []).length ? 'next: ' + h.queued_classes.map((c) => c + 1).join(', ') : 'empty'],
      ['fallback', h.fallback || 'none', h.fallback ? 'bad' : ''],
      ['last error', h.last_error || '-', h.last_error ? 'bad' : ''],
    ]);
  }
  function renderComponents() {
    rows($('components'), st.components.map((c) => [c.name,
      c.state === 'missing' ? 'missing' : `${c.state} (${fmt(c.age_ms / 1000, 1)} s ago)`,
      c.state === 'ok' ? 'ok' : 'bad']));
    const k = st.counters;
    $('counters').textContent = `prompts ${k.prompts} · commands ${k.commands} · heartbeats ${k.heartbeats} · refused: no token ${k.unauthorised}, invalid ${k.invalid}`;
    const p = $('presence');
    p.textContent = `operator: ${st.operatorPresent ? 'present (heartbeat on)' : 'absent'}`;
    p.className = 'badge ' + (st.operatorPresent ? 'ok' : 'warn');
  }
  function renderBanners() {
    const b = [];
    if (!st.connected) b.push(['disconnected', 'Console disconnected: reconnecting. Without the console heartbeat rt-core holds.']);
    if (st.hello && st.hello.token_required && !st.authorised) {
      b.push(['auth', 'View only: this console requires its token for control (open the URL printed at its start, /?token=...).']);
    }
    if (st.status && st.status.state === 8) {
      b.push(['fault', `E-STOP latched (${ESTOP_SOURCES[st.status.estop_source] ?? ''}) ${st.status.estop_reason}: Clear fault to release.`]);
    } else if (st.status && st.status.state === 7) {
      b.push(['fault', `Drive fault: ${st.status.estop_reason}. Clear fault to recover.`]);
    }
    // One line for every stale component, one for every missing one: the banners stay short.
    const stale = st.components.filter((c) => c.state === 'stale');
    const missing = st.components.filter((c) => c.state === 'missing');
    if (stale.length) b.push(['stale', 'Stale: ' + stale.map((c) => `${c.name} (nothing for ${fmt(c.age_ms / 1000, 1)} s)`).join(', ')]);
    if (missing.length) b.push(['missing', 'Missing (never heard since the console started): ' + missing.map((c) => c.name).join(', ')]);
    if (st.health && st.health.fallback) b.push(['fallback', `Fallback running: ${st.health.fallback}`]);
    hooks.banners = b.map(([k, t]) => `${k}: ${t}`);
    $('banners').innerHTML = b.map(([k, t]) => `<div class="banner ${k}" data-kind="${k}">${esc(t)}</div>`).join('');
  }

  let toastTimer = null;
  function toast(text, err) {
    const t = $('toast');
    t.textContent = text; t.className = 'show' + (err ? ' err' : '');
    clearTimeout(toastTimer);
    toastTimer = setTimeout(() => { t.className = ''; }, 2500);
  }

  fitCanvas();
  renderBanners();
  connect();
})();
