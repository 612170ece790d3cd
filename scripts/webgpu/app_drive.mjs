// Drives the web app (web/index.html) in headless Chromium through
// playwright-core and checks it against the native `estimate` example:
//   (a) the browser's demo pose equals the native pose within 0.5 deg / 0.5 cm,
//   (b) the canvas is saved as a screenshot and the estimate's box overlay is
//       really drawn (overlay-coloured pixels along the projected box edges),
//   (c) a malformed reference-set JSON, a corrupt weights file and bad
//       options each show the documented error text in the page (no hang),
//   (d) options round-trip through the Rust serde structs in camelCase,
//   (e) with REAL_JSON (a real capture's query, written by webgpu_test.sh): the
//       photo is localized by SIFT keypoints in wasm (in the app's Web Workers), as natively, and the
//       browser's pose equals the native one within the same tolerance; the
//       page is asked for the images the estimator reads and no others,
//   (f) after (e), a reload: the capture's keypoints come from the page's
//       IndexedDB keypoint cache, and the pose is the same as extracting.
// Prints the browser's per-stage timings next to the native ones.
// Usage: node app_drive.mjs URL TIMEOUT_S USER_DATA_DIR NATIVE_JSON SCREENSHOT_PNG [REAL_JSON]
import { readFileSync } from "node:fs";
import { createRequire } from "node:module";
const require = createRequire(process.env.PLAYWRIGHT_CORE_DIR + "/");
const { chromium } = require("playwright-core");

const [url, timeoutS, userDataDir, nativePath, shotPath, realPath] = process.argv.slice(2);
const native = JSON.parse(readFileSync(nativePath, "utf8")).network;
const args = (process.env.CHROMIUM_FLAGS || "").split(/\s+/).filter(Boolean);
const TOL_DEG = 0.5, TOL_CM = 0.5;
const OVERLAY = [0, 230, 64];   // web/app.js GREEN = mfos::viz::GREEN

const failures = [];
const check = (ok, what) => { console.log(`${ok ? "ok  " : "FAIL"} ${what}`); if (!ok) failures.push(what); };

function rotationDiffDeg(a, b) {
  let tr = 0;
  for (let i = 0; i < 9; i++) tr += a[i] * b[i];
  return (Math.acos(Math.min(1, Math.max(-1, (tr - 1) / 2))) * 180) / Math.PI;
}

const ctx = await chromium.launchPersistentContext(userDataDir, {
  executablePath: process.env.CHROMIUM || "/usr/bin/chromium",
  headless: true, args, timeout: 60_000, viewport: { width: 1200, height: 1000 },
});
try {
  const page = await ctx.newPage();
  page.on("console", (m) => { if (m.type() === "error") console.error(`console.error: ${m.text()}`); });
  page.on("pageerror", (e) => console.error(`pageerror: ${e.message}`));
  const settled = () => page.waitForFunction(
    () => ["done", "error", "no-webgpu", "idle"].includes(window.mfosApp?.state), null,
    { timeout: Number(timeoutS) * 1000, polling: 250 });

  await page.goto(url);
  await settled();
  const state = await page.evaluate(() => window.mfosApp.state);
  const error = await page.evaluate(() => window.mfosApp.error);
  check(state === "done", `demo run finished (state ${state}${error ? `: ${error}` : ""})`);
  if (state !== "done") throw new Error("demo run did not finish");
  const r = await page.evaluate(() => {
    const { coordsImage: c, confidenceImage: f, ...rest } = window.mfosApp.last;
    const differ = c && f && c.data.some((v, i) => v !== f.data[i]);
    return { ...rest, mapSizes: [c?.width, f?.width], mapsDiffer: differ };
  });
  console.log(`browser adapter: ${r.adapter}`);

  // (a) same pose as native
  check(r.ok && !!native.pose, `both sides found a pose (browser ok=${r.ok}, native ${native.pose ? "pose" : native.no_pose})`);
  if (r.ok && native.pose) {
    const dr = rotationDiffDeg(r.R, native.pose.R);
    const dt = Math.hypot(...r.t.map((x, i) => x - native.pose.t[i])) * 100;
    check(dr <= TOL_DEG && dt <= TOL_CM,
      `browser pose = native pose: ${dr.toFixed(4)} deg, ${dt.toFixed(4)} cm (tolerance ${TOL_DEG} deg, ${TOL_CM} cm); ` +
      `inliers ${r.inliers} vs ${native.inliers}`);
    if (r.errors) console.log(`browser error vs ground truth: ${r.errors.rotationDeg.toFixed(2)} deg, ${r.errors.translationCm.toFixed(2)} cm`);
  }
  check(r.mapSizes[0] > 0 && r.mapSizes[1] > 0 && r.mapsDiffer,
    `coordinate and confidence maps returned (${r.mapSizes.join(", ")} px, distinct: ${r.mapsDiffer})`);

  // The demo's renders are too small for keypoints ("auto" leaves them off),
  // so only its 16 encoded views were asked for.
  const demoRefs = await page.evaluate(() => ({ n: window.mfosApp.refsCache?.refs?.paths?.length,
    kp: window.mfosApp.refsCache?.refs?.keypointViews, summary: window.mfosApp.refsCache?.refs?.keypointSummary }));
  check(demoRefs.n === 16 && demoRefs.kp === 0 && /off/.test(demoRefs.summary ?? ""),
    `demo references: ${demoRefs.n} images asked for, ${demoRefs.kp} keypoint views (${demoRefs.summary})`);

  // (b) screenshot + the overlay is on the canvas along the projected edges
  await page.locator("#figure").screenshot({ path: shotPath });
  console.log(`screenshot: ${shotPath}`);
  const overlay = await page.evaluate(([corners, scale, col]) => {
    const c = document.getElementById("query");
    const px = c.getContext("2d").getImageData(0, 0, c.width, c.height).data;
    const edges = window.mfosBoxEdges;
    const near = (x, y) => {   // an overlay pixel within 1 px of (x, y)
      for (let dy = -1; dy <= 1; dy++) for (let dx = -1; dx <= 1; dx++) {
        const X = Math.round(x) + dx, Y = Math.round(y) + dy;
        if (X < 0 || Y < 0 || X >= c.width || Y >= c.height) continue;
        const i = 4 * (Y * c.width + X);
        if (Math.abs(px[i] - col[0]) + Math.abs(px[i + 1] - col[1]) + Math.abs(px[i + 2] - col[2]) < 60) return true;
      }
      return false;
    };
    let hit = 0, total = 0, inside = 0;
    for (let e = 0; e < edges.length; e += 2) {
      const a = corners[edges[e]], b = corners[edges[e + 1]];
      for (let s = 0.1; s < 0.95; s += 0.1) {
        const x = (a[0] + s * (b[0] - a[0])) * scale, y = (a[1] + s * (b[1] - a[1])) * scale;
        if (x < 0 || y < 0 || x >= c.width || y >= c.height) continue;
        total++;
        if (near(x, y)) hit++;
      }
    }
    // Control: overlay-coloured pixels anywhere (the check must be able to fail).
    for (let i = 0; i < px.length; i += 4) {
      if (Math.abs(px[i] - col[0]) + Math.abs(px[i + 1] - col[1]) + Math.abs(px[i + 2] - col[2]) < 60) inside++;
    }
    return { hit, total, coloured: inside, pixels: px.length / 4 };
  }, [r.boxCorners, r.canvasScale, OVERLAY]);
  check(overlay.total >= 40 && overlay.hit >= 0.9 * overlay.total,
    `box overlay drawn: ${overlay.hit}/${overlay.total} points along the projected edges have overlay pixels ` +
    `(${overlay.coloured} of ${overlay.pixels} canvas pixels are overlay-coloured)`);

  // A second run on the loaded estimator: warm timings (the first run includes
  // WebGPU pipeline compilation).
  const w = await page.evaluate(async () => {
    await window.mfosApp.runDemo();
    const { coordsImage, confidenceImage, ...rest } = window.mfosApp.last;
    return rest;
  });
  check(!r.refsReused && w.refsReused, "the second run reuses the encoded references (first run encodes them)");
  check(w.ok && rotationDiffDeg(w.R, r.R) < 1e-3 && w.t.every((x, i) => Math.abs(x - r.t[i]) < 1e-9),
    "second (warm) run gives the same pose");

  // A user's own data through the form: the demo folder as a dropped folder,
  // query 0 as a picked file with K and box typed in: the same pose as the demo run.
  await page.setInputFiles("#refdir", "demo");
  await page.waitForFunction(() => window.mfosApp.user.ready === true, null, { timeout: 30_000 });
  await page.setInputFiles("#qimage", "demo/test/000001/rgb/000000.png");
  await page.fill("#qk", "140.8, 140.8, 63.5, 63.5");
  await page.fill("#qbox", "27 33 73 57");
  await page.evaluate(() => { window.mfosApp.last = null; window.mfosApp.state = "submitted"; });
  await page.click("#run");
  await settled();
  const u = await page.evaluate(() => ({ state: window.mfosApp.state, error: window.mfosApp.error,
    refset: window.mfosApp.user.refsetPath, R: window.mfosApp.last?.R, t: window.mfosApp.last?.t }));
  check(u.state === "done" && u.refset === "demo/refsets/obj_000001.json" && rotationDiffDeg(u.R, r.R) < 1e-3 &&
    u.t.every((x, i) => Math.abs(x - r.t[i]) < 1e-9),
    `own data via the form (folder demo/, refset ${u.refset}) gives the demo pose (state ${u.state}${u.error ? `: ${u.error}` : ""})`);

  // Options go through the Rust serde structs in camelCase: what load() is
  // given comes back from .options, every other field at its default.
  const o = await page.evaluate(async () => {
    const E = window.mfosApp.estimator.constructor;
    const d = await window.mfosApp.demoInputs();
    const est = await E.load(d.weights, { numRefs: 12, ransac: { thresholdPx: 7 } });
    return { got: est.options, defaults: E.defaultOptions() };
  });
  const want = { ...o.defaults, numRefs: 12, ransac: { ...o.defaults.ransac, thresholdPx: 7 } };
  check(JSON.stringify(o.got) === JSON.stringify(want) && o.defaults.numRefs === 16 && "weightPrecision" in o.defaults &&
    "lmIterations" in o.defaults.ransac, `options round-trip in camelCase (${JSON.stringify(o.got)})`);
  // The TypeScript declarations (hand-written in web/src/lib.rs) name every option.
  const dts = readFileSync("web/pkg/mfos_web.d.ts", "utf8");
  const undeclared = [...Object.keys(o.defaults), ...Object.keys(o.defaults.ransac), ...Object.keys(o.defaults.keypoints)].filter((k) => !dts.includes(`${k}?:`));
  check(undeclared.length === 0, `mfos_web.d.ts declares every option (missing: ${undeclared.join(", ") || "none"})`);
  // The README's two-argument call type-checks: `name` and `extractor` are optional.
  const enc = dts.match(/encodeReferences\(([^)]*)\)/)?.[1] ?? "";
  check(/name\?: string/.test(enc) && /extractor\?: KeypointExtractor/.test(enc) && dts.includes("export type KeypointExtractor"),
    `mfos_web.d.ts: encodeReferences(${enc})`);

  // (e) a real photograph: keypoint localization in wasm against the native estimate
  if (realPath) {
    const spec = JSON.parse(readFileSync(realPath, "utf8"));
    const nat = JSON.parse(readFileSync(spec.native, "utf8"));
    const natLog = readFileSync(spec.nativeLog, "utf8");
    const views = JSON.parse(readFileSync(spec.refset, "utf8")).views.length;
    // Through the app's own run (as a user's data): the estimator at its defaults.
    const realRun = () => page.evaluate(async (spec) => {
      const d = await window.mfosApp.demoInputs();
      const root = new URL("/", location.href);
      const fetchBytes = async (u) => new Uint8Array(await (await fetch(u)).arrayBuffer());
      const refsetUrl = new URL(spec.refset, root);
      const asked = [];
      const images = (p) => { asked.push(p); return fetchBytes(new URL(p, refsetUrl)); };
      const refset = { text: await (await fetch(refsetUrl)).text(), name: spec.refset, images };
      const query = { image: await fetchBytes(new URL(spec.image, root)), K: spec.K, box: spec.box, gt: spec.gt,
        label: spec.image };
      // The page thread's longest stall while it runs (the SIFT runs in workers).
      let last = performance.now(), worstStallMs = 0;
      const probe = setInterval(() => { const now = performance.now(); worstStallMs = Math.max(worstStallMs, now - last); last = now; }, 50);
      await window.mfosApp.run({ weights: d.weights, weightsKey: d.weightsKey, options: {}, refset, query });
      clearInterval(probe);
      const { coordsImage, confidenceImage, ...r } = window.mfosApp.last;
      return { r, state: window.mfosApp.state, error: window.mfosApp.error, asked: asked.length, worstStallMs,
        distinct: new Set(asked).size, pose: document.getElementById("pose").textContent,
        timings: document.getElementById("timings").textContent };
    }, spec);
    // The page's keypoint cache (IndexedDB) starts empty, so this run extracts.
    await page.evaluate(() => new Promise((done) => {
      const q = indexedDB.deleteDatabase("mfos-keypoints");
      q.onsuccess = q.onerror = q.onblocked = done;
    }));
    const b = await realRun();
    check(b.state === "done", `real photograph run finished (state ${b.state}${b.error ? `: ${b.error}` : ""})`);
    const photoShot = shotPath.replace(/\.png$/, "_photo.png");
    await page.locator("#figure").screenshot({ path: photoShot });
    console.log(`screenshot: ${photoShot}`);
    b.summary = b.r.keypointSummary;
    console.log(`real photograph ${spec.image}: browser ${b.summary}`);
    console.log(`  native: ${(natLog.match(/SIFT keypoints of \d+ views \(.*/) || ["?"])[0]}`);
    check(b.r.keypointWorkerViews === views && b.summary?.includes(`${views} of them extracted by the page's workers`) &&
      b.timings.includes(`${views} extracted in ${b.r.keypointWorkers} workers`),
      `real photograph: the ${views} views' SIFT ran in ${b.r.keypointWorkers} Web Workers (${b.r.keypointWorkerViews} views)`);
    check(b.r.keypointViews === views && b.asked === views && b.distinct === views,
      `real photograph: all ${views} reference photos asked for once (${b.asked} asks, ${b.distinct} distinct) ` +
      `and given keypoints (${b.r.keypointViews}); ${b.r.numRefs} encoded`);
    check(b.pose.includes(`localized by SIFT keypoints: ${b.r.keypoints?.inliers} inliers`) &&
      b.timings.includes(`SIFT keypoints (${views} views`), `the page says how the pose was found: "${b.pose.split("\n").at(-1)}"`);
    check(b.r.ok && !!b.r.keypoints && !!nat.keypoints,
      `real photograph localized by keypoints on both sides (browser ${b.r.keypoints ? `${b.r.keypoints.inliers} inliers` : b.r.noPose ?? "network pose"}, ` +
      `native ${nat.keypoints ? `${nat.keypoints.inliers} inliers` : "network pose"})`);
    if (b.r.errors) console.log(`  browser error vs ground truth: ${b.r.errors.rotationDeg.toFixed(2)} deg, ${b.r.errors.translationCm.toFixed(2)} cm`);
    if (b.r.ok && nat.pose) {
      const dr = rotationDiffDeg(b.r.R, nat.pose.R);
      const dt = Math.hypot(...b.r.t.map((x, i) => x - nat.pose.t[i])) * 100;
      check(dr <= TOL_DEG && dt <= TOL_CM,
        `real photograph: browser pose = native pose: ${dr.toFixed(4)} deg, ${dt.toFixed(4)} cm ` +
        `(tolerance ${TOL_DEG} deg, ${TOL_CM} cm); keypoint inliers ${b.r.keypoints?.inliers} vs ${nat.keypoints?.inliers}, ` +
        `pairs ${b.r.keypoints?.pairs} vs ${nat.keypoints?.pairs}, views [${b.r.keypoints?.views}] vs [${nat.keypoints?.views}]`);
    }
    console.log(`  browser: references ${b.r.refsWallMs.toFixed(0)} ms (keypoints ${b.r.keypointMs.toFixed(0)} ms), ` +
      `query ${b.r.estimateWallMs.toFixed(0)} ms (keypoint PnP in pnpMs ${b.r.timingsMs.pnpMs.toFixed(0)}); ` +
      `native: references ${(natLog.match(/(\d+) views in (\d+) ms/) || [])[2] ?? "?"} ms (2 threads), query ${nat.timings_ms.total.toFixed(0)} ms ` +
      `(pnp ${nat.timings_ms.pnp.toFixed(0)})`);

    // (f) the page's keypoint cache: a new page load reads the 50 views' keypoints
    // from IndexedDB instead of extracting them, and gives the same pose.
    check(b.r.keypointCacheHits === 0 && b.summary?.includes(`0 from the keypoint cache, ${views} extracted and kept`),
      `keypoint cache, first visit: ${b.r.keypointCacheHits} of ${views} views read, the rest extracted and kept ("${b.summary}")`);
    await page.reload();
    await settled();
    const again = await realRun();
    const a = again.r;
    check(again.state === "done" && a.keypointCacheHits === views && a.keypointSummary?.includes("(all from the keypoint cache)") &&
      again.timings.includes(`${views} read from the browser's keypoint cache`),
      `keypoint cache, after a reload: ${a.keypointCacheHits} of ${views} views read from IndexedDB ("${a.keypointSummary}")`);
    if (a.ok && b.r.ok) {
      // The cached keypoints are the extracted ones, so the pose is bit-identical.
      const diff = Math.max(...a.R.map((x, i) => Math.abs(x - b.r.R[i])), ...a.t.map((x, i) => Math.abs(x - b.r.t[i])));
      check(diff === 0 && a.keypoints?.inliers === b.r.keypoints?.inliers && a.keypoints?.pairs === b.r.keypoints?.pairs,
        `keypoint cache: the same pose as extracting (largest difference of R and t: ${diff}; inliers ` +
        `${a.keypoints?.inliers} vs ${b.r.keypoints?.inliers}, pairs ${a.keypoints?.pairs} vs ${b.r.keypoints?.pairs})`);
    } else {
      check(false, `keypoint cache: both runs give a pose (${a.ok}, ${b.r.ok})`);
    }
    check(a.keypointWorkerViews === 0, `keypoint cache: no view sent to the workers after the reload (${a.keypointWorkerViews})`);
    console.log(`  keypoint step: extracted ${b.r.keypointMs.toFixed(0)} ms (workers ${b.r.keypointWorkerMs?.toFixed(0)} ms), ` +
      `from the page's cache ${a.keypointMs.toFixed(0)} ms; references in all ${b.r.refsWallMs.toFixed(0)} -> ${a.refsWallMs.toFixed(0)} ms; ` +
      `the page thread's longest stall ${b.worstStallMs.toFixed(0)} / ${again.worstStallMs.toFixed(0)} ms`);
  }

  // (c) documented errors, shown in the page, no hang
  const errorCase = async (what, mutate, expect) => {
    await page.evaluate(async (m) => {
      const d = await window.mfosApp.demoInputs();
      new Function("d", m)(d);
      await window.mfosApp.run(d);
    }, mutate);
    const shown = await page.textContent("#error");
    const st = await page.evaluate(() => window.mfosApp.state);
    check(st === "error" && expect.every((e) => shown.includes(e)), `${what}: page shows "${shown}"`);
  };
  await errorCase("malformed refset JSON", 'd.refset.text = d.refset.text.slice(0, 120);',
    ["demo/refsets/obj_000001.json:", "invalid JSON"]);
  await errorCase("refset with a bad field", 'd.refset.text = d.refset.text.replace(\'"kind": "cuboid"\', \'"kind": "sphere"\');',
    ["demo/refsets/obj_000001.json:", "kind"]);
  await errorCase("unknown option", "d.options = { numRefs: 16, tauMn: 1.5 };", ["tauMn", "unknown field", "tauMin"]);
  await errorCase("option of the wrong type", 'd.options = { ransac: { thresholdPx: "five" } };',
    ["ransac.thresholdPx", "invalid type"]);
  await errorCase("option out of range", "d.options = { numRefs: 0 };", ["numRefs", "at least 1"]);
  await errorCase("corrupt weights", 'd.weights = d.weights.slice(0, 4000); d.weightsKey = "truncated";',
    ["checkpoint weights: not a valid safetensors file"]);

  // The README example runs as written (web/example.html holds it verbatim).
  const readme = readFileSync("README.md", "utf8").match(/```js\n([\s\S]*?)```/);
  const example = readFileSync("web/example.html", "utf8");
  check(!!readme && example.includes(readme[1]), "web/example.html holds the README's JS example verbatim");
  await page.goto(new URL("example.html", url).href);
  const pre = await page.waitForSelector("pre", { timeout: Number(timeoutS) * 1000 }).then((e) => e.textContent());
  const t3 = JSON.parse(pre);
  check(Array.isArray(t3) && t3.length === 3 && Math.hypot(...t3.map((x, i) => x - r.t[i])) < 1e-9,
    `the README example prints the app's translation (${pre})`);

  // timings, browser next to native (native: one cold run of the estimate example)
  const t = r.timingsMs, tw = w.timingsMs, n = native.timings_ms;
  console.log("per-stage timings (ms)       browser cold  browser warm  native cold");
  const f = (x) => (x ?? NaN).toFixed(1).padStart(14);
  const row = (k, a, b, c) => console.log(`  ${k.padEnd(27)}${f(a)}${f(b)}${f(c)}`);
  // References: encoded and waited for (browser and native); the warm run reuses them.
  row(`references (${r.numRefs} views)`, r.refsWallMs, w.refsWallMs, native.encode_ms);
  row("query decode (CPU)", t.decodeMs, tw.decodeMs, NaN);
  row("query crop (CPU)", t.cropMs, tw.cropMs, n.crop);
  row("query network (GPU)", t.networkMs, tw.networkMs, n.network);
  row("query PnP (CPU)", t.pnpMs, tw.pnpMs, n.pnp);
  row("query total", r.estimateWallMs, w.estimateWallMs, n.total);
  console.log(`app_timings: ${JSON.stringify({ cold: { ...t, references: r.refsWallMs, load: r.loadMs, queryWall: r.estimateWallMs },
    warm: { ...tw, references: w.refsWallMs, queryWall: w.estimateWallMs }, native: { ...n, references: native.encode_ms } })}`);
} catch (e) {
  failures.push(e.message.split("\n")[0]);
  console.error(`web_app_test: ${e.message.split("\n")[0]}`);
} finally {
  await ctx.close();
}
console.log(failures.length ? `web_app_test: FAILED (${failures.length}): ${failures.join("; ")}` : "web_app_test: all checks passed");
process.exit(failures.length ? 1 : 0);
