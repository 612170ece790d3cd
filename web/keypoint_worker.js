// One worker of keypoint_workers.js: a KeypointJob in, its keypoint-cache
// entry (mfos_web's keypointEntry) out.
import init, { keypointEntry } from "./pkg/mfos_web.js";

const ready = init();
self.onmessage = async (e) => {
  const j = e.data;
  try {
    await ready;
    const entry = keypointEntry(j.gray, j.width, j.height, j.scale, j.originX, j.originY, j.maxKeypoints);
    self.postMessage({ entry }, [entry.buffer]);
  } catch (err) {
    self.postMessage({ error: String(err?.message ?? err) });
  }
};
