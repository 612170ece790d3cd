// Reference keypoints in parallel in a web page: a pool of Web Workers, each
// running the wasm build's `keypointEntry` (SIFT on one grey region), for
// `Estimator.encodeReferences(refsetJson, images, name, extractor)`. The wasm
// build has no threads, so on the page's own thread the 50 views of a photo
// capture take about 13 s and block it; the workers share that out over the
// cores and leave the page's thread free.
//
//   import { keypointWorkers } from "./keypoint_workers.js";
//   const extractor = keypointWorkers();              // navigator.hardwareConcurrency workers, at most 8
//   const refs = await est.encodeReferences(text, images, name, extractor);
//   extractor.terminate();                            // or keep it for the next reference set
//
// Each worker loads the same pkg/mfos_web.js (and its wasm) as the page.

/** A KeypointExtractor backed by `count` module workers. */
export function keypointWorkers(count = Math.min(globalThis.navigator?.hardwareConcurrency || 2, 8)) {
  const url = new URL("./keypoint_worker.js", import.meta.url);
  const workers = [];      // started at the first job (a page whose references are not photos starts none)
  const queue = [];        // jobs not started: { job, resolve, reject }
  const busy = new Map();  // worker -> its job
  const dead = new Set();  // workers that failed to start
  const pump = () => {
    if (dead.size === workers.length) {
      while (queue.length) queue.shift().reject(new Error("keypoint workers: none could start"));
      return;
    }
    for (const w of workers) {
      if (busy.has(w) || dead.has(w) || queue.length === 0) continue;
      const item = queue.shift();
      busy.set(w, item);
      // The grey bytes move to the worker (the page keeps no copy).
      w.postMessage(item.job, [item.job.gray.buffer]);
    }
  };
  const start = (w) => {
    w.onmessage = (e) => {
      const item = busy.get(w);
      busy.delete(w);
      if (e.data.error) item.reject(new Error(`keypoint worker: ${e.data.error}`));
      else item.resolve(e.data.entry);
      pump();
    };
    w.onerror = (e) => {
      const item = busy.get(w);
      busy.delete(w);
      dead.add(w);
      item?.reject(new Error(`keypoint worker: ${e.message || "failed to start"}`));
      e.preventDefault();
      pump();
    };
    return w;
  };
  const extract = (jobs) => {
    while (workers.length < Math.max(1, count)) workers.push(start(new Worker(url, { type: "module" })));
    return Promise.all(jobs.map((job) => new Promise((resolve, reject) => {
      queue.push({ job, resolve, reject });
      pump();
    })));
  };
  extract.workers = Math.max(1, count);
  // Stop the workers (jobs under way are rejected); a later call starts new ones.
  extract.terminate = () => {
    workers.forEach((w) => w.terminate());
    for (const item of [...busy.values(), ...queue.splice(0)]) item.reject(new Error("keypoint workers terminated"));
    workers.length = 0;
    busy.clear();
    dead.clear();
  };
  return extract;
}
