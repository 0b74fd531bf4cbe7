// Drive the lifelike viewer in Debian's headless chromium (playwright-core) and report what it saw.
// Usage: node browser_check.mjs VIEWER_URL ARTEFACT_DIR [MISSING_THREE_URL] [TARGET] [REPORT_HTML]
// Prints one JSON object on stdout; screenshots go to ARTEFACT_DIR (the Python test compares them).
import { mkdtemp, rm } from 'node:fs/promises';
import os from 'node:os';
import path from 'node:path';
import { chromium } from 'playwright-core';

const [url, artefacts, missingUrl, target = 'smile', reportPath] = process.argv.slice(2);
const executablePath = process.env.CHROMIUM || '/usr/bin/chromium';
const args = ['--no-sandbox', '--disable-gpu', '--use-angle=swiftshader', '--enable-unsafe-swiftshader',
  '--disable-background-networking', '--disable-component-update', '--disable-sync', '--no-first-run',
  '--disable-quic', '--disable-default-apps', '--disable-extensions'];
const started = Date.now();
const userDataDir = await mkdtemp(path.join(os.tmpdir(), 'lifelike-chromium-'));
const report = { console: [], errors: [], failedRequests: [], shots: {} };
const context = await chromium.launchPersistentContext(userDataDir, {
  executablePath, headless: true, args, viewport: { width: 1100, height: 760 },
});

function watch(page) {
  page.on('console', (m) => { report.console.push({ type: m.type(), text: m.text() }); if (m.type() === 'error') report.errors.push(m.text()); });
  page.on('pageerror', (e) => report.errors.push(`pageerror: ${e.message}`));
  page.on('requestfailed', (r) => report.failedRequests.push(`${r.url()} ${r.failure() && r.failure().errorText} at ${Date.now() - started} ms`));
  page.on('response', (r) => { if (r.status() >= 400) report.failedRequests.push(`${r.url()} ${r.status()}`); });
}

// wait for two animation frames so the viewer's on-demand render has run
const settle = (page) => page.evaluate(() => new Promise((r) => requestAnimationFrame(() => requestAnimationFrame(r))));
async function shot(page, name) {
  report.steps = (report.steps || []).concat(`${name} ${Date.now() - started}`);
  await settle(page);
  const file = path.join(artefacts, `${name}.png`);
  await page.locator('#stage canvas').screenshot({ path: file });
  report.shots[name] = file;
}

try {
  const page = await context.newPage();
  watch(page);
  const t0 = Date.now();
  await page.goto(url);
  await page.waitForSelector('body[data-state="ready"], body[data-state="error"]', { timeout: 90000 });
  report.loadMs = Date.now() - t0;
  report.state = await page.evaluate(() => document.body.dataset.state);
  report.message = await page.evaluate(() => document.getElementById('message').textContent);
  if (report.state === 'ready') {
    report.sliders = await page.$$eval('#targets input[type=range]', (els) => els.map((e) => e.dataset.target));
    report.presets = await page.$$eval('#presets button', (els) => els.map((e) => e.dataset.preset));
    report.api = await page.evaluate(() => ({ targetNames: lifelike.targetNames, hasHair: lifelike.hasHair,
      hasCoarse: lifelike.hasCoarse, hairTargetNames: lifelike.hairTargetNames, softwareRendering: lifelike.softwareRendering }));
    report.rowsHidden = await page.evaluate(() => Object.fromEntries(['row-hair', 'row-coarse', 'section-presets']
      .map((id) => [id, document.getElementById(id).hidden])));
    await shot(page, 'neutral');
    if (!report.sliders.includes(target)) {  // a rig without that target: look only
      await page.screenshot({ path: path.join(artefacts, 'page.png') });
      throw new Error(`no slider named ${target}`);
    }
    const hair0 = await page.evaluate(() => lifelike.hairPositions());
    // move the slider as a person does: the range input's value, then its input event (playwright's fill)
    await page.locator(`#targets input[data-target="${target}"]`).fill('1');
    await shot(page, 'slider');
    await page.screenshot({ path: path.join(artefacts, 'page.png') });  // the kept artefact: frontal, weight 1
    const hair1 = await page.evaluate(() => lifelike.hairPositions());
    report.weights = await page.evaluate(() => lifelike.weights());
    // median time of one weight change + frame (software rendering here: an upper bound)
    report.updateMs = await page.evaluate((t) => {
      const times = [];
      for (let i = 0; i < 5; i++) {
        const start = performance.now();
        lifelike.setWeight(t, i % 2 ? 1 : 0.5);
        lifelike.timeFrame();
        times.push(performance.now() - start);
      }
      lifelike.setWeight(t, 1);
      lifelike.renderNow();
      return times.sort((a, b) => a - b)[2];
    }, target);
    report.frameMs = await page.evaluate(() => [0, 1, 2].map(() => lifelike.timeFrame()).sort((a, b) => a - b)[1]);
    report.hairBefore = hair0;
    report.hairAfter = hair1;
    if (!report.rowsHidden['row-hair']) {
      await page.locator('#toggle-hair').uncheck();
      await shot(page, 'slider_nohair');
      await page.locator('#toggle-hair').check();
    }
    if (!report.rowsHidden['row-coarse']) {
      await page.locator('#toggle-coarse').check();
      await shot(page, 'coarse');
      await page.locator('#toggle-coarse').uncheck();
    }
    if (!(await page.evaluate(() => document.getElementById('row-clay').hidden))) {
      await page.locator('#toggle-clay').check();
      await shot(page, 'clay');
      await page.locator('#toggle-clay').uncheck();
    }
    await page.locator('#toggle-wireframe').check();
    await shot(page, 'wireframe');
    await page.locator('#toggle-wireframe').uncheck();
    await page.locator('#light-azimuth').fill('-70');
    await shot(page, 'light');
    await page.locator('#light-azimuth').fill('40');
    await page.locator('#presets button[data-preset="sing"]').click().catch(() => {});
    report.singWeights = await page.evaluate(() => lifelike.weights());
    await page.locator('#presets button[data-preset="neutral"]').click();
    await shot(page, 'neutral_again');
    // a drag orbits the camera
    const box = await page.locator('#stage canvas').boundingBox();
    await page.mouse.move(box.x + box.width / 2, box.y + box.height / 2);
    await page.mouse.down();
    await page.mouse.move(box.x + box.width / 2 + 160, box.y + box.height / 2 + 20, { steps: 8 });
    await page.mouse.up();
    await shot(page, 'orbit');
    await page.screenshot({ path: path.join(artefacts, 'page_orbit.png') });
    // the head / pixel-aligned face toggle: it reloads the page with ?face=1 and back
    if (!(await page.evaluate(() => document.getElementById('row-face').hidden))) {
      const loaded = async () => {
        await page.waitForSelector('body[data-state="ready"], body[data-state="error"]', { timeout: 90000 });
        return page.evaluate(() => ({ state: document.body.dataset.state, search: location.search,
          checked: document.getElementById('toggle-face').checked, hasHair: window.lifelike ? lifelike.hasHair : null }));
      };
      await Promise.all([page.waitForNavigation(), page.locator('#toggle-face').check()]);
      report.faceToggle = { face: await loaded() };
      await shot(page, 'face');
      await Promise.all([page.waitForNavigation(), page.locator('#toggle-face').uncheck()]);
      report.faceToggle.head = await loaded();
      await shot(page, 'head_again');
    }
  }
  await page.close();
  if (missingUrl) {
    const other = await context.newPage();
    const errorsBefore = report.errors.length;
    other.on('console', () => {});
    await other.goto(missingUrl);
    await other.waitForSelector('body[data-state="error"], body[data-state="ready"]', { timeout: 30000 });
    report.missing = {
      state: await other.evaluate(() => document.body.dataset.state),
      message: await other.evaluate(() => document.getElementById('message').textContent),
    };
    await other.screenshot({ path: path.join(artefacts, 'missing_three.png') });
    report.errors.length = errorsBefore;
  }
  if (reportPath) {
    // report.html from disk with every request off the machine blocked: it must be whole offline
    const page = await context.newPage();
    await page.route((u) => !u.href.startsWith('file:') && !u.href.startsWith('data:'), (route) => {
      report.reportRequests = (report.reportRequests || []).concat(route.request().url());
      return route.abort();
    });
    await page.goto('file://' + reportPath);
    report.reportImages = await page.$$eval('img', (els) => els.map((e) => ({ complete: e.complete, width: e.naturalWidth, alt: e.alt })));
    await page.screenshot({ path: path.join(artefacts, 'report.png'), fullPage: true });
    await page.close();
  }
} catch (error) {
  report.exception = String(error && error.stack ? error.stack : error);
} finally {
  await context.close();
  await rm(userDataDir, { recursive: true, force: true });
}
process.stdout.write(JSON.stringify(report));
