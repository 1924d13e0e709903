// The console in a real browser: frames, click/shift-click/drag prompts (before and after a
// resize), resets, e-stop and the other commands, the presence heartbeat, mask overlays, the
// stale banner. Each STEP is checked on the bus by console/tests/browser.rs.
import { url, step, launch, canvasRect, shown, acks, waitAcks, shot, run } from './lib.mjs';

run(async () => {
  const { page, close } = await launch({ width: 1280, height: 800 });
  await page.goto(url + '/');
  await page.waitForFunction(() => window.vcaConsole.framesPainted > 0);
  await page.screenshot({ path: shot('01-frame.png') });
  await step('frame', { shown: await shown(page) });

  // Click at an integer client position; the Rust side computes the expected frame pixel.
  await page.keyboard.press('1');
  let rect = await canvasRect(page);
  let cx = Math.round(rect.left + 0.3 * rect.width), cy = Math.round(rect.top + 0.6 * rect.height);
  let before = await shown(page), n = await acks(page);
  await page.mouse.click(cx, cy);
  await waitAcks(page, n + 1);
  await step('click', { rect, cx, cy, before, after: await shown(page) });

  // Resize the window: the canvas shrinks; conversion must follow.
  await page.setViewportSize({ width: 900, height: 620 });
  await page.waitForFunction((w) => document.getElementById('view').getBoundingClientRect().width < w - 1, rect.width);
  rect = await canvasRect(page);
  cx = Math.round(rect.left + 0.71 * rect.width); cy = Math.round(rect.top + 0.23 * rect.height);
  before = await shown(page); n = await acks(page);
  await page.keyboard.down('Shift');
  await page.mouse.click(cx, cy);
  await page.keyboard.up('Shift');
  await waitAcks(page, n + 1);
  await page.screenshot({ path: shot('02-resized-points.png') });
  await step('shift-click', { rect, cx, cy, before, after: await shown(page) });

  // Class 3 (key 3), drag a box.
  await page.keyboard.press('3');
  rect = await canvasRect(page);
  const a = [Math.round(rect.left + 0.2 * rect.width), Math.round(rect.top + 0.7 * rect.height)];
  const b = [Math.round(rect.left + 0.45 * rect.width), Math.round(rect.top + 0.3 * rect.height)];
  n = await acks(page);
  await page.mouse.move(a[0], a[1]);
  await page.mouse.down();
  await page.mouse.move(b[0], b[1], { steps: 6 });
  await page.mouse.up();
  await waitAcks(page, n + 1);
  await page.screenshot({ path: shot('03-box.png') });
  await step('drag', { rect, a, b });

  // Reset class 3 by key, class 1 by its button.
  n = await acks(page);
  await page.keyboard.press('r');
  await waitAcks(page, n + 1);
  await step('reset-key', {});
  n = await acks(page);
  await page.click('[data-reset="0"]');
  await waitAcks(page, n + 1);
  await step('reset-button', {});

  // E-stop: space bar (focus on the page body), then the button.
  await page.evaluate(() => document.activeElement && document.activeElement.blur());
  n = await acks(page);
  await page.keyboard.press('Space');
  await waitAcks(page, n + 1);
  await step('estop-key', {});
  n = await acks(page);
  await page.click('#estop');
  await waitAcks(page, n + 1);
  await step('estop-button', {});

  // Robot and recording commands.
  n = await acks(page);
  for (const c of ['enable', 'home', 'clear_fault', 'disable']) await page.click(`[data-cmd="${c}"]`);
  await page.fill('#task', 'pick the red block');
  await page.click('[data-cmd="start_episode"]');
  await page.selectOption('#failure', 'handover');
  await page.click('[data-stop="failure"]');
  await page.click('[data-cmd="discard_episode"]');
  // A teleoperated handover: H held (a held key repeats; one begin, one end), then the button.
  await page.keyboard.down('h');
  await page.keyboard.down('h');
  await page.keyboard.up('h');
  await page.hover('#handover');
  await page.mouse.down();
  await page.mouse.up();
  await page.keyboard.press('2');
  await page.click('#select-class');
  await waitAcks(page, n + 12);
  await step('commands', {});
  await step('heartbeat', {});

  // Masks: the Rust side publishes two rectangles; the overlay must show in the screenshot.
  await page.setViewportSize({ width: 1280, height: 800 });
  await page.waitForFunction((w) => document.getElementById('view').getBoundingClientRect().width > w + 1, rect.width);
  await page.waitForTimeout(150);
  rect = await canvasRect(page);
  await page.screenshot({ path: shot('04-before-masks.png') });
  const drawn = await page.evaluate(() => window.vcaConsole.masksDrawn);
  await step('publish-masks', {});
  await page.waitForFunction((k) => window.vcaConsole.masksDrawn > k, drawn);
  await page.evaluate(() => new Promise((r) => requestAnimationFrame(() => requestAnimationFrame(r))));
  await page.screenshot({ path: shot('05-masks.png') });
  await step('masks', { rect, before: shot('04-before-masks.png'), after: shot('05-masks.png'),
    dpr: await page.evaluate(() => window.devicePixelRatio) });

  // rt-core latches an e-stop and the ml-worker reports a fallback: both banners, the badge, the
  // panels.
  await step('publish-status', {});
  await page.waitForFunction(() => window.vcaConsole.banners.some((b) => b.startsWith('fallback: Fallback running: ground-truth-masks'))
    && window.vcaConsole.banners.some((b) => b.startsWith('fault: E-STOP latched')));
  await page.screenshot({ path: shot('06-estop-fallback.png') });
  await step('status-shown', { badge: await page.textContent('#robot-state'), rt: await page.textContent('#rt'),
    worker: await page.textContent('#worker') });

  // The camera stops: the stale banner must appear.
  await step('stop-camera', {});
  await page.waitForFunction(() => window.vcaConsole.banners.some((b) => b.startsWith('stale:') && b.includes('camera/head')), null, { timeout: 6000 });
  await page.screenshot({ path: shot('07-stale.png') });
  await step('stale', { banners: await page.evaluate(() => window.vcaConsole.banners) });

  await close();
  await step('closed', {});
});
