// The examiner's walk-through in a real browser (Debian's chromium, driven by playwright-core):
// open the page with the token, pick the camera and the recording, scrub to a frame, drag the
// view and see it change, click on the source to aim, measure the pole (known height), export,
// and read the verification the page shows. A screenshot of each step goes to SHOTS.
// Usage: node walkthrough.js URL SCENE.json SHOTS POLE_CM   (exit status 0 = every check held)
"use strict";
const { chromium } = require("playwright-core");
const fs = require("fs");
const path = require("path");

const [url, sceneFile, shots, poleCm] = process.argv.slice(2);
const scene = JSON.parse(fs.readFileSync(sceneFile, "utf8"));
const landmark = (name) => scene.landmarks.find((l) => l.name === name).pixel;
fs.mkdirSync(shots, { recursive: true });
let stepNo = 0;
function check(cond, what) {
  if (!cond) throw new Error("check failed: " + what);
  console.log("ok: " + what);
}

// SPEC §2: the pixel of a world direction in a flat view (azimuth A, elevation E, no roll).
function viewPixel(dir, v) {
  const r = Math.PI / 180;
  const [A, E] = [v.azimuth * r, v.elevation * r];
  let [x, y, z] = dir;
  // Ry(A)ᵀ then Rx(E)ᵀ.
  [x, z] = [x * Math.cos(A) - z * Math.sin(A), x * Math.sin(A) + z * Math.cos(A)];
  [y, z] = [y * Math.cos(E) - z * Math.sin(E), y * Math.sin(E) + z * Math.cos(E)];
  const f = v.size[0] / 2 / Math.tan(v.hfov * r / 2);
  return [v.size[0] / 2 + f * x / z, v.size[1] / 2 - f * y / z];
}
function equirectDir([u, v], W, H) {
  const a = 2 * Math.PI * (u / W - 0.5), e = Math.PI * (0.5 - v / H);
  return [Math.cos(e) * Math.sin(a), Math.sin(e), Math.cos(e) * Math.cos(a)];
}

(async () => {
  const browser = await chromium.launch({
    executablePath: process.env.CHROMIUM || "/usr/bin/chromium",
    args: ["--headless", "--no-sandbox", "--disable-gpu", "--disable-background-networking"],
  });
  const page = await browser.newPage({ viewport: { width: 1600, height: 1000 } });
  const errors = [];
  page.on("pageerror", (e) => errors.push(e.message));
  const shot = async (name) => {
    stepNo += 1;
    await page.screenshot({ path: path.join(shots, String(stepNo).padStart(2, "0") + "-" + name + ".png") });
  };
  const state = () => page.evaluate(() => {
    const s = window.flat360;
    return { frame: s.frame, views: s.views.map((v) => ({ azimuth: v.azimuth, elevation: v.elevation, roll: v.roll, hfov: v.hfov, size: v.size })) };
  });
  const viewSrc = () => page.$eval("#view-0", (i) => i.src);
  const waitFull = (frame) => page.waitForFunction((f) => {
    const i = document.getElementById("view-0");
    return i && i.complete && i.dataset.quality === "full" && i.dataset.frame === String(f) && i.naturalWidth > 0;
  }, frame, { timeout: 30000 });

  // 1. The page, opened with the token.
  await page.goto(url);
  await page.waitForFunction(() => document.getElementById("status").textContent === "ready", null, { timeout: 30000 });
  await waitFull(0);
  await shot("opened");
  const cams = await page.$$eval("#camera option", (o) => o.map((x) => x.value));
  check(cams.includes("room"), "the camera is listed");
  const recs = await page.$$eval("#recording option", (o) => o.map((x) => x.textContent));
  check(recs.length === 1 && recs[0].startsWith("clip.mp4") && recs[0].includes("20 frames"), "the recording is listed with its frames: " + recs);

  // 2. Pick the camera and the recording.
  await page.selectOption("#camera", "room");
  await page.selectOption("#recording", { index: 0 });
  await waitFull(0);
  await shot("picked");

  // 3. Scrub: the timeline to frame 11, then one frame on with the key, one back.
  await page.$eval("#timeline", (t) => { t.value = 11; t.dispatchEvent(new Event("input")); t.dispatchEvent(new Event("change")); });
  await waitFull(11);
  await page.keyboard.press("ArrowRight");
  await waitFull(12);
  await page.waitForFunction(() => document.getElementById("frameinfo").dataset.frame === "12");
  const info = await page.textContent("#frameinfo");
  check(/frame 12\/19/.test(info) && /pts \d+/.test(info) && info.includes("00:00:01.200") && info.includes("wall clock 2026-03-14T09:26:54.200Z"), "frame, pts, time and wall clock are shown: " + info);
  await page.keyboard.press("ArrowLeft");
  await waitFull(11);
  await shot("scrubbed-frame-11");

  // 4. Drag the view: its direction changes and the picture with it.
  const before = await state();
  const beforeSrc = await viewSrc();
  const beforePixels = await page.locator("#view-0").screenshot();
  const box = await page.locator("#view-0").boundingBox();
  await page.mouse.move(box.x + box.width / 2, box.y + box.height / 2);
  await page.mouse.down();
  for (let k = 1; k <= 10; k++) await page.mouse.move(box.x + box.width / 2 - 12 * k, box.y + box.height / 2 + 3 * k);
  await page.mouse.up();
  await page.waitForFunction((src) => {
    const i = document.getElementById("view-0");
    return i.dataset.quality === "full" && i.src !== src && i.complete;
  }, beforeSrc, { timeout: 30000 });
  const after = await state();
  const afterPixels = await page.locator("#view-0").screenshot();
  check(after.views[0].azimuth > before.views[0].azimuth + 5, "dragging left turns the view right: " + before.views[0].azimuth.toFixed(2) + " → " + after.views[0].azimuth.toFixed(2));
  check(after.views[0].elevation > before.views[0].elevation, "dragging down tilts it up");
  check(!beforePixels.equals(afterPixels), "the view's picture changed");
  await shot("dragged");

  // 5. Click on the source to aim: at the middle of the pole.
  const [W, H] = [scene.width, scene.height];
  const foot = landmark("pole 0 foot"), top = landmark("pole 0 top");
  const mid = [(foot[0] + top[0]) / 2, (foot[1] + top[1]) / 2];
  const src = await page.locator("#source").boundingBox();
  await page.mouse.click(src.x + mid[0] * src.width / W, src.y + mid[1] * src.height / H);
  await page.waitForFunction(() => Math.abs(window.flat360.views[0].azimuth) < 1, null, { timeout: 30000 });
  await waitFull(11);
  const aimed = await state();
  const wantEl = 180 * (0.5 - mid[1] / H);
  check(Math.abs(aimed.views[0].azimuth) < 0.5 && Math.abs(aimed.views[0].elevation - wantEl) < 0.5,
    "click-to-aim points the view at the pole: az " + aimed.views[0].azimuth.toFixed(2) + ", el " + aimed.views[0].elevation.toFixed(2));
  await page.waitForTimeout(400);
  await shot("aimed-at-pole");

  // 6. Measure the pole on the view: feet, head; camera height 150 cm.
  await page.check('input[name="mode"][value="measure"]');
  await page.fill("#reference-height", "150");
  const v = aimed.views[0];
  const vb = await page.locator("#view-0").boundingBox();
  const at = (p) => { const [u, w] = viewPixel(equirectDir(p, W, H), v); return [vb.x + u * vb.width / v.size[0], vb.y + w * vb.height / v.size[1]]; };
  const [fx, fy] = at(foot), [hx, hy] = at(top);
  await page.mouse.click(fx, fy);
  await page.mouse.click(hx + 6, hy + 4); // a careless click …
  await page.waitForFunction(() => document.getElementById("measure-result").dataset.height, null, { timeout: 30000 });
  // … then refined by dragging the head's handle onto the pole's top.
  const handle = page.locator("#views svg circle.handle").nth(1);
  const hb = await handle.boundingBox();
  await page.mouse.move(hb.x + hb.width / 2, hb.y + hb.height / 2);
  await page.mouse.down();
  await page.mouse.move(hx + 3, hy + 2);
  await page.mouse.move(hx, hy);
  await page.mouse.up();
  await page.waitForFunction((want) => {
    const h = parseFloat(document.getElementById("measure-result").dataset.height);
    return Math.abs(h - want) < want * 0.01;
  }, parseFloat(poleCm), { timeout: 30000 }).catch(() => {});
  const height = parseFloat(await page.$eval("#measure-result", (e) => e.dataset.height));
  const sigma = parseFloat(await page.$eval("#measure-result", (e) => e.dataset.sigma));
  check(Math.abs(height - poleCm) < poleCm * 0.01, "the pole measures " + height.toFixed(2) + " ± " + sigma.toFixed(2) + " cm (known: " + poleCm + ")");
  check(sigma > 0, "with an uncertainty");

  // 6b. Level the camera with a vertical: two points along the pole (off the handles).
  const along = (t) => at([foot[0] + (top[0] - foot[0]) * t, foot[1] + (top[1] - foot[1]) * t]);
  await page.click("#vertical-add");
  const [ax, ay] = along(0.25), [bx, by] = along(0.75);
  await page.mouse.click(ax, ay);
  await page.mouse.click(bx, by);
  await page.waitForFunction(() => {
    const m = window.flat360.lastMeasure;
    return m && m.verticals && m.verticals.length === 1;
  }, null, { timeout: 30000 });
  check(/1 vertical/.test(await page.textContent("#verticals")), "the page says one vertical levels the camera");
  const levelled = parseFloat(await page.$eval("#measure-result", (e) => e.dataset.height));
  check(Math.abs(levelled - poleCm) < poleCm * 0.02, "levelled by the vertical, the pole measures " + levelled.toFixed(2) + " cm");
  await shot("measured");

  // 7. Export; the page shows what was written and the verification.
  await page.fill("#note", "pole by the door, walk-through");
  await page.click("#export");
  await page.waitForFunction(() => document.getElementById("export-result").dataset.ok !== undefined, null, { timeout: 60000 });
  const exported = await page.textContent("#export-result");
  check(exported.includes("frame_000011_original.png") && exported.includes("measurement"), "the page lists what was written");
  check(exported.includes("verification: passed"), "and that the case ledger verified: " + exported.split("\n").pop());
  await shot("exported");

  // 7b. A bookmark: saved, listed, deleted.
  await page.fill("#bookmark-name", "pole");
  await page.click("#bookmark-add");
  await page.waitForFunction(() => document.querySelectorAll("#bookmarks li").length === 1, null, { timeout: 30000 });
  check((await page.textContent("#bookmarks")).includes("pole — frame 11"), "the bookmark is listed");
  await page.click("#bookmarks li .bookmark-delete");
  await page.waitForFunction(() => document.querySelectorAll("#bookmarks li").length === 0, null, { timeout: 30000 });
  check(true, "and deleted");

  // 8. Several views at once.
  await page.click("#quad");
  await page.waitForFunction(() => [...document.querySelectorAll("#views img")].filter((i) => i.dataset.quality === "full").length === 4, null, { timeout: 60000 });
  check((await page.$$("#views .view")).length === 4, "quad 90°: four views");
  await shot("quad");

  check(errors.length === 0, "no script errors: " + errors.join("; "));
  console.log(JSON.stringify({ height, sigma }));
  await browser.close();
})().catch(async (e) => {
  console.error(e.stack || String(e));
  process.exit(1);
});
