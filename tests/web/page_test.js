// Drives the page of a running `episodic serve` in Debian's headless chromium:
// browses the memory, uploads a clip through the page and waits for the
// matches, opens an episode (reconstruction and prediction videos), and, when
// a scene is given, draws the recalled motion on it. Fails on any console
// error or uncaught exception in the page.
//
//   node tests/web/page_test.js URL CLIP SCREENSHOT.png [SCENE.png]
//
// Exit 0 on success; prints "page test: ..." lines.
"use strict";
const puppeteer = require("puppeteer-core");

const [url, clip, screenshot, scene] = process.argv.slice(2);
if (!url || !clip || !screenshot) {
  console.error("usage: node page_test.js URL CLIP SCREENSHOT.png [SCENE.png]");
  process.exit(2);
}
const chromium = process.env.EPISODIC_CHROMIUM || "/usr/bin/chromium";

function fail(message) {
  console.error("page test: FAIL: " + message);
  process.exit(1);
}

(async () => {
  const browser = await puppeteer.launch({
    executablePath: chromium,
    headless: true,
    args: ["--no-sandbox", "--disable-gpu", "--disable-dev-shm-usage", "--no-first-run",
           "--disable-background-networking", "--autoplay-policy=no-user-gesture-required"],
  });
  const errors = [];
  try {
    const page = await browser.newPage();
    await page.setViewport({ width: 1280, height: 1000 });
    page.on("console", (m) => { if (m.type() === "error") errors.push("console: " + m.text()); });
    page.on("pageerror", (e) => errors.push("page error: " + e.message));
    page.on("requestfailed", (r) => {
      // The events stream is cut when the page closes; anything else is an error.
      if (!r.url().endsWith("/v1/events")) errors.push("request failed: " + r.url() + " " + r.failure().errorText);
    });
    // Nothing may come from outside the server.
    const origin = new URL(url).origin;
    page.on("request", (r) => {
      const u = r.url();
      if (!u.startsWith(origin) && !u.startsWith("data:") && !u.startsWith("blob:"))
        errors.push("request outside the server: " + u);
    });

    await page.goto(url, { waitUntil: "load" });
    // Browse: the first page of episodes with their key frames.
    await page.waitForFunction(() => document.querySelectorAll("#episodes .card").length > 0, { timeout: 20000 });
    const browsed = await page.$$eval("#episodes .card", (c) => c.length);
    const info = await page.$eval("#browse-info", (e) => e.textContent);
    console.log("page test: browse shows " + browsed + " episodes (" + info + ")");
    await page.waitForFunction(() => [...document.querySelectorAll("#episodes .card img")]
        .every((i) => i.complete && i.naturalWidth > 0), { timeout: 20000 });

    // Recall: upload the clip through the page's file input.
    const input = await page.$("#recall-file");
    await input.uploadFile(clip);
    await page.waitForFunction(() => document.querySelectorAll("#matches .match").length > 0 ||
                                     document.querySelector("#recall-status").classList.contains("error"),
                               { timeout: 30000 });
    const status = await page.$eval("#recall-status", (e) => e.textContent);
    const matches = await page.$$eval("#matches .match", (cards) => cards.map((c) => ({
      title: c.querySelector(".title").textContent,
      score: parseFloat(c.querySelector(".score").textContent.replace("score ", "")),
      frames: c.querySelectorAll(".frames img").length,
    })));
    if (matches.length === 0) fail("no match appeared after the upload: " + status);
    for (const m of matches) {
      if (!(m.score >= -1 && m.score <= 1.0001)) fail("a match's score is not a cosine similarity: " + m.score);
      if (m.frames === 0) fail("a match shows no key frame");
    }
    await page.waitForFunction(() => [...document.querySelectorAll("#matches .match img")]
        .every((i) => i.complete && i.naturalWidth > 0), { timeout: 20000 });
    console.log("page test: recall shows " + matches.length + " matches, best '" + matches[0].title +
                "' score " + matches[0].score.toFixed(4) + " (" + status + ")");
    await page.screenshot({ path: screenshot, fullPage: true });
    console.log("page test: screenshot " + screenshot);

    // One episode: its reconstruction and prediction play beside its frames.
    await page.click("#matches .match");
    await page.waitForFunction(() => {
      const v = (id) => document.getElementById(id);
      return v("episode-recon").readyState >= 2 && v("episode-pred").readyState >= 2 &&
             v("episode-recon-strip").naturalWidth > 0 && v("episode-pred-strip").naturalWidth > 0;
    }, { timeout: 30000 });
    const video = await page.$eval("#episode-recon", (v) => [v.videoWidth, v.videoHeight]);
    console.log("page test: episode view plays a " + video[0] + "x" + video[1] + " reconstruction and prediction");

    if (scene) {
      const actInput = await page.$("#act-file");
      await actInput.uploadFile(scene);
      await page.waitForFunction(() => (!document.querySelector("#act-picture").hidden &&
                                        document.querySelector("#act-picture").naturalWidth > 0) ||
                                       document.querySelector("#act-status").classList.contains("error"),
                                 { timeout: 60000 });
      const actStatus = await page.$eval("#act-status", (e) => e.textContent);
      if (actStatus) fail("act: " + actStatus);
      const summary = await page.$eval("#act-summary", (e) => e.textContent);
      console.log("page test: act drew " + summary.split("\n")[2]);
      await page.screenshot({ path: screenshot.replace(/\.png$/, "-act.png"), fullPage: true });
    }
  } finally {
    await browser.close();
  }
  if (errors.length) fail(errors.join("\n"));
  console.log("page test: ok");
})().catch((e) => fail(e.stack || String(e)));
