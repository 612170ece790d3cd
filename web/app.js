// The mfos web app: loads the wasm build (web/pkg, from scripts/web_build.sh),
// estimates the demo query on load and draws the result; the form runs a
// user's own reference set and query. `window.mfosApp` is the handle the
// headless-browser test (scripts/web_app_test.sh) drives.
import init, { Estimator, boxEdges } from "./pkg/mfos_web.js";
import { keypointWorkers } from "./keypoint_workers.js";

const DEMO = new URL("../demo/", import.meta.url);
const GREEN = "rgb(0,230,64)";   // the estimate (as mfos::viz::GREEN in the native figure)
const BLUE = "rgb(40,120,255)";  // the ground truth (mfos::viz::BLUE)
const KEYPOINT_CACHE = "mfos-keypoints";  // IndexedDB database of the reference photos' SIFT keypoints
const $ = (id) => document.getElementById(id);

const app = {
  state: "starting",   // starting | running | done | error | no-webgpu
  estimator: null,
  weightsKey: null,
  last: null,          // the last EstimateResult (+ extras)
  error: null,
};
window.mfosApp = app;

function setState(state, text) {
  app.state = state;
  document.body.dataset.state = state;
  $("status").textContent = text ?? state;
}

function showError(e) {
  const msg = e && e.message ? e.message : String(e);
  app.error = msg;
  $("error").textContent = msg;
  setState("error", "error");
  return msg;
}

async function fetchBytes(url) {
  const r = await fetch(url);
  if (!r.ok) throw new Error(`${url}: HTTP ${r.status}`);
  return new Uint8Array(await r.arrayBuffer());
}

async function fetchJson(url) {
  const r = await fetch(url);
  if (!r.ok) throw new Error(`${url}: HTTP ${r.status}`);
  return r.json();
}

/** Why WebGPU cannot run here, or null. */
async function webgpuProblem() {
  if (!("gpu" in navigator)) {
    return "This browser offers no WebGPU (navigator.gpu is undefined). Use a current Chrome or Edge " +
      "(113+) over https:// or http://localhost; Firefox and Safari need WebGPU enabled. On Linux, " +
      "Chromium needs --enable-unsafe-webgpu (and --enable-features=Vulkan for a real GPU).";
  }
  const adapter = await navigator.gpu.requestAdapter();
  if (!adapter) {
    return "WebGPU is present but offered no adapter (navigator.gpu.requestAdapter() returned null). " +
      "Turn on hardware acceleration in the browser settings, update the GPU driver, or start " +
      "Chromium with --enable-unsafe-webgpu.";
  }
  return null;
}

// ---------------------------------------------------------------- paths (folder drops)

function normalizePath(p) {
  const out = [];
  for (const part of p.split("/")) {
    if (part === "" || part === ".") continue;
    if (part === "..") out.pop(); else out.push(part);
  }
  return out.join("/");
}

function dirname(p) {
  const i = p.lastIndexOf("/");
  return i < 0 ? "" : p.slice(0, i);
}

// ---------------------------------------------------------------- estimation

/** Load weights once per source (a URL string or bytes; `key` names them). */
async function loadWeights(bytes, key, options) {
  const k = key + JSON.stringify(options ?? {});
  if (app.estimator && app.weightsKey === k) return app.estimator;
  app.estimator = null;
  const est = await Estimator.load(bytes, options);
  // Keep the reference photos' SIFT keypoints in this browser's IndexedDB: a
  // capture's second visit reads them instead of extracting them again.
  est.keypointCache = KEYPOINT_CACHE;
  app.estimator = est;
  app.weightsKey = k;
  $("adapter").textContent = est.adapter;
  return est;
}

/**
 * One full run: weights -> references -> estimate -> figure.
 * refset: { text, name, images } (images: an ImageProvider)
 * query:  { image (bytes/Blob/ImageBitmap), K, box, gt?: {R, t}, label }
 */
async function run({ weights, weightsKey, options, refset, query }) {
  setState("running", "loading weights");
  $("error").textContent = "";
  app.error = null;
  const t0 = performance.now();
  const est = await loadWeights(weights, weightsKey, options);
  const tLoad = performance.now() - t0;
  // An encoded reference set is reused while the estimator and the reference
  // set (JSON, name, image source) stay the same: the object's views are
  // encoded once, each further query runs only its own network pass.
  const c = app.refsCache;
  const reuse = c && c.est === est && c.text === refset.text && c.name === refset.name && c.images === refset.images;
  const t1 = performance.now();
  let refs;
  if (reuse) {
    refs = c.refs;
  } else {
    setState("running", `encoding references (K = ${est.options.numRefs}; SIFT keypoints too where the views are photos)`);
    if (c && c.est === est) c.refs.free();
    app.refsCache = null;
    // Photo references' SIFT keypoints run in Web Workers, one per core.
    app.extractor ??= keypointWorkers();
    refs = await est.encodeReferences(refset.text, refset.images, refset.name, app.extractor);
    app.refsCache = { est, text: refset.text, name: refset.name, images: refset.images, refs };
  }
  const tRefs = performance.now() - t1;
  setState("running", "estimating");
  const t2 = performance.now();
  const r = await est.estimate(refs, query.image, query.K, query.box, { maps: true });
  const tEst = performance.now() - t2;
  const result = { ...r, label: query.label, encodeMs: refs.encodeMs, refsWallMs: tRefs, refsReused: !!reuse,
                   estimateWallMs: tEst, loadMs: tLoad, adapter: est.adapter, numRefs: refs.count,
                   keypointViews: refs.keypointViews, keypointMs: refs.keypointMs, keypointSummary: refs.keypointSummary,
                   keypointCacheHits: refs.keypointCacheHits, keypointWorkerViews: refs.keypointWorkerViews,
                   keypointWorkerMs: refs.keypointWorkerMs,
                   keypointWorkers: app.extractor?.workers };
  if (query.gt) result.gtCorners = Array.from(refs.projectBox(query.gt.R, query.gt.t, query.K));
  await draw(result, query);
  app.last = result;
  setState("done", r.ok ? "done" : `no pose (${r.noPose})`);
  return result;
}

function drawBox(ctx, corners, scale, color) {
  const e = boxEdges();
  ctx.strokeStyle = color;
  ctx.lineWidth = 2;
  ctx.beginPath();
  for (let i = 0; i < e.length; i += 2) {
    const [a, b] = [corners[e[i]], corners[e[i + 1]]];
    if (![...a, ...b].every(Number.isFinite)) continue;
    ctx.moveTo(a[0] * scale, a[1] * scale);
    ctx.lineTo(b[0] * scale, b[1] * scale);
  }
  ctx.stroke();
}

function pairs(flat) {
  const out = [];
  for (let i = 0; i < flat.length; i += 2) out.push([flat[i], flat[i + 1]]);
  return out;
}

async function toBitmap(image) {
  if (image instanceof ImageBitmap) return image;
  if (image instanceof Uint8Array || image instanceof ArrayBuffer) image = new Blob([image]);
  return createImageBitmap(image);
}

function drawMap(canvas, imageData) {
  const ctx = canvas.getContext("2d");
  ctx.fillStyle = "#000";
  ctx.fillRect(0, 0, canvas.width, canvas.height);
  if (!imageData) return;
  const tmp = new OffscreenCanvas(imageData.width, imageData.height);
  tmp.getContext("2d").putImageData(imageData, 0, 0);
  ctx.imageSmoothingEnabled = false;
  ctx.drawImage(tmp, 0, 0, canvas.width, canvas.height);
}

async function draw(result, query) {
  const bmp = await toBitmap(query.image);
  const canvas = $("query");
  const side = 384;
  const scale = side / Math.max(bmp.width, bmp.height);
  canvas.width = Math.round(bmp.width * scale);
  canvas.height = Math.round(bmp.height * scale);
  const ctx = canvas.getContext("2d");
  ctx.imageSmoothingEnabled = false;
  ctx.drawImage(bmp, 0, 0, canvas.width, canvas.height);
  result.canvasScale = scale;
  if (result.gtCorners) drawBox(ctx, pairs(result.gtCorners), scale, BLUE);
  if (result.ok) drawBox(ctx, result.boxCorners, scale, GREEN);
  drawMap($("coords"), result.coordsImage);
  drawMap($("conf"), result.confidenceImage);

  const f = (x, d = 4) => Number(x).toFixed(d);
  let text = `${result.label}\n`;
  if (result.ok) {
    text += `R = [${result.R.map((x) => f(x)).join(", ")}]\nt = [${result.t.map((x) => f(x)).join(", ")}] m\n`;
    text += result.keypoints
      ? `localized by SIFT keypoints: ${result.keypoints.inliers} inliers of ${result.keypoints.pairs} 2D-3D pairs ` +
        `(reference views ${result.keypoints.views.join(", ")})`
      : `network pose: inliers ${result.inliers} of ${result.sampledPoints}, mean confidence ${f(result.meanConfidence, 2)}`;
    if (query.gt) {
      const e = poseError(result, query.gt);
      result.errors = e;
      text += `\nerror vs ground truth: ${f(e.rotationDeg, 2)} deg, ${f(e.translationCm, 2)} cm`;
    }
  } else {
    text += `no pose: ${result.reason}`;
  }
  $("pose").textContent = text;
  const t = result.timingsMs;
  $("timings").innerHTML = "<tr><th>stage</th><th>ms</th></tr>" + [
    ["load weights + WebGPU device", result.loadMs],
    [result.refsReused ? `references: reused (${result.numRefs} views encoded by an earlier run)`
      : `references: select, crop, pointmaps, encode (${result.numRefs} views)` +
        (result.keypointViews ? `, SIFT keypoints (${result.keypointViews} views, CPU: ${f(result.keypointMs, 0)} ms` +
          (result.keypointWorkerViews ? `, ${result.keypointWorkerViews} extracted in ${result.keypointWorkers} workers` : "") +
          (result.keypointCacheHits ? `, ${result.keypointCacheHits} read from the browser's keypoint cache)` : ")") : ""),
      result.refsWallMs],
    ["query: decode image", t.decodeMs],
    ["query: crop (CPU)", t.cropMs],
    ["query: network (WebGPU)", t.networkMs],
    ["query: PnP (CPU)", t.pnpMs],
    ["query: total", result.estimateWallMs],
  ].map(([k, v]) => `<tr><td>${k}</td><td>${f(v, 1)}</td></tr>`).join("");
}

/** Rotation (deg) and translation (cm) error, as mfos::geometry's. */
function poseError(r, gt) {
  let tr = 0;
  for (let i = 0; i < 3; i++) for (let j = 0; j < 3; j++) tr += r.R[3 * i + j] * gt.R[3 * i + j];
  const c = Math.min(1, Math.max(-1, (tr - 1) / 2));
  const dt = Math.hypot(...r.t.map((x, i) => x - gt.t[i]));
  return { rotationDeg: (Math.acos(c) * 180) / Math.PI, translationCm: dt * 100 };
}

// ---------------------------------------------------------------- demo data

// One image source for the demo's references (its identity lets a second run
// reuse the encoded set).
const DEMO_REFSET = new URL("refsets/obj_000001.json", DEMO);
const demoRefImages = (path) => fetchBytes(new URL(path, DEMO_REFSET));

async function demoInputs() {
  const refsetUrl = DEMO_REFSET;
  const scene = new URL("test/000001/", DEMO);
  const [cam, gt, info, text] = await Promise.all([
    fetchJson(new URL("scene_camera.json", scene)),
    fetchJson(new URL("scene_gt.json", scene)),
    fetchJson(new URL("scene_gt_info.json", scene)),
    fetch(refsetUrl).then((r) => r.text()),
  ]);
  const id = "0";
  return {
    weights: await fetchBytes(new URL("mfos_demo.safetensors", DEMO)),
    weightsKey: "demo",
    refset: {
      text,
      name: "demo/refsets/obj_000001.json",
      // Image paths in the JSON are relative to it; only the selected views are fetched.
      images: demoRefImages,
    },
    query: {
      image: await fetchBytes(new URL("rgb/000000.png", scene)),
      K: cam[id].cam_K,
      // bop_toolkit box (w = xmax - xmin) -> the estimator's edge coordinates.
      box: info[id][0].bbox_obj.map((v, i) => (i >= 2 ? v + 1 : v)),
      gt: { R: gt[id][0].cam_R_m2c, t: gt[id][0].cam_t_m2c.map((x) => x / 1000) },
      label: "demo query test/000001/000000",
    },
  };
}

app.demoInputs = demoInputs;
app.run = (inputs) => run(inputs).catch((e) => { showError(e); return { error: app.error }; });
app.runDemo = async (options) => app.run({ ...(await demoInputs()), options });

// ---------------------------------------------------------------- user data

const user = { files: new Map(), refsetPath: null };

/** Remember the dropped files; the reference set is the first JSON file (in
 *  path order) with "proxy" and "views" at its top level. */
async function setFiles(entries) {
  user.files = new Map(entries.map(([p, f]) => [normalizePath(p), f]));
  user.refsetPath = null;
  const jsons = [...user.files.keys()].filter((p) => p.toLowerCase().endsWith(".json")).sort();
  const sets = [];
  for (const p of jsons) {
    try {
      const v = JSON.parse(await user.files.get(p).text());
      if (v && typeof v === "object" && "proxy" in v && "views" in v) sets.push(p);
    } catch { /* not a reference set; a broken one is reported when it is the only JSON */ }
  }
  user.refsetPath = sets[0] ?? (jsons.length === 1 ? jsons[0] : null);
  $("refinfo").textContent = user.refsetPath
    ? `reference set ${user.refsetPath} (${user.files.size} files)` +
      (sets.length > 1 ? `; ${sets.length} reference sets, using the first` : "")
    : `no reference-set JSON (with "proxy" and "views") among ${user.files.size} files: the demo set is used`;
  user.ready = true;
}

async function walk(entry, out) {
  if (entry.isFile) {
    out.push([entry.fullPath.replace(/^\//, ""), await new Promise((ok, no) => entry.file(ok, no))]);
  } else if (entry.isDirectory) {
    const reader = entry.createReader();
    for (;;) {
      const batch = await new Promise((ok, no) => reader.readEntries(ok, no));
      if (!batch.length) break;
      for (const e of batch) await walk(e, out);
    }
  }
}

function parseNumbers(text, what, counts) {
  const v = text.split(/[\s,]+/).filter(Boolean).map(Number);
  if (!counts.includes(v.length) || !v.every(Number.isFinite)) {
    throw new Error(`${what}: expected ${counts.join(" or ")} numbers, got "${text}"`);
  }
  return v;
}

async function runUser() {
  try {
    const demo = await demoInputs();
    let refset = demo.refset;
    if (user.refsetPath) {
      const base = dirname(user.refsetPath);
      refset = {
        text: await user.files.get(user.refsetPath).text(),
        name: user.refsetPath,
        images: (path) => {
          const f = user.files.get(normalizePath(base ? `${base}/${path}` : path));
          if (!f) throw new Error(`${path} is not among the dropped files`);
          return f;
        },
      };
    }
    const file = $("qimage").files[0];
    const query = file
      ? { image: file, K: parseNumbers($("qk").value, "K", [4, 9]), box: parseNumbers($("qbox").value, "box", [4]),
          label: file.name }
      : demo.query;
    const numRefs = Number($("numrefs").value) || 16;
    await app.run({ weights: demo.weights, weightsKey: "demo", options: { numRefs }, refset, query });
  } catch (e) {
    showError(e);
  }
}

$("refdir").addEventListener("change", (ev) => {
  user.ready = false;
  setFiles([...ev.target.files].map((f) => [f.webkitRelativePath || f.name, f]));
});
const drop = $("drop");
drop.addEventListener("dragover", (ev) => { ev.preventDefault(); drop.classList.add("over"); });
drop.addEventListener("dragleave", () => drop.classList.remove("over"));
drop.addEventListener("drop", async (ev) => {
  ev.preventDefault();
  drop.classList.remove("over");
  const out = [];
  for (const item of ev.dataTransfer.items) {
    const entry = item.webkitGetAsEntry && item.webkitGetAsEntry();
    if (entry) await walk(entry, out);
  }
  await setFiles(out);
});
$("run").addEventListener("click", runUser);
app.user = user;

// ---------------------------------------------------------------- start

(async () => {
  try {
    const problem = await webgpuProblem();
    if (problem) {
      $("nowebgpu").style.display = "block";
      $("nowebgpu").textContent = problem;
      app.error = problem;
      setState("no-webgpu", "WebGPU unavailable");
      return;
    }
    setState("running", "loading the wasm module");
    await init();
    window.mfosBoxEdges = Array.from(boxEdges());   // for the test's overlay check
    if (new URLSearchParams(location.search).has("noauto")) {
      setState("idle", "ready");
      return;
    }
    await app.runDemo();
  } catch (e) {
    showError(e);
  }
})();
