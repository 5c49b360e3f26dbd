// A picture of the page for the README: node screenshot.js URL CAMERA OUT.png
"use strict";
const { chromium } = require("playwright-core");
const [url, camera, out] = process.argv.slice(2);
(async () => {
  const browser = await chromium.launch({
    executablePath: process.env.CHROMIUM || "/usr/bin/chromium",
    args: ["--headless", "--no-sandbox", "--disable-gpu", "--disable-background-networking"],
  });
  const page = await browser.newPage({ viewport: { width: 1600, height: 900 } });
  await page.goto(url);
  await page.waitForFunction(() => document.getElementById("status").textContent === "ready", null, { timeout: 60000 });
  await page.selectOption("#camera", camera);
  const full = () => page.waitForFunction(() => [...document.querySelectorAll("#views img")].every((i) => i.dataset.quality === "full" && i.complete), null, { timeout: 120000 });
  await page.waitForFunction(() => document.querySelectorAll("#views img").length > 0);
  await full();
  await page.waitForTimeout(1500);
  await page.screenshot({ path: out, type: out.endsWith(".png") ? "png" : "jpeg", quality: out.endsWith(".png") ? undefined : 82 });
  await browser.close();
})().catch((e) => { console.error(e.stack || String(e)); process.exit(1); });
