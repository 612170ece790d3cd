// The IndexedDB side of the page's keypoint cache (mfos-web's `keypointCache`):
// one object store, "entries", of Uint8Array values by string key. The Rust
// side decides the keys and the bytes (mfos::estimator::KeypointCache entries,
// and one list of keys per reference set); this file only moves bytes.
// Every function resolves to an empty answer where the page has no IndexedDB
// (a private window may refuse it) and rejects with an Error naming the database.

const STORE = "entries";

function fail(name, what, e) {
  return new Error(`IndexedDB "${name}": ${what}: ${e?.message ?? e ?? "unknown error"}`);
}

function open(name) {
  return new Promise((resolve, reject) => {
    const idb = globalThis.indexedDB;
    if (!idb) return resolve(null);
    let req;
    try {
      req = idb.open(name, 1);
    } catch (e) {
      return reject(fail(name, "cannot open", e));
    }
    req.onupgradeneeded = () => req.result.createObjectStore(STORE);
    req.onsuccess = () => resolve(req.result);
    req.onerror = () => reject(fail(name, "cannot open", req.error));
    req.onblocked = () => reject(fail(name, "cannot open", "blocked by another tab"));
  });
}

function transact(db, name, mode, what, body) {
  return new Promise((resolve, reject) => {
    const tx = db.transaction(STORE, mode);
    const result = body(tx.objectStore(STORE));
    tx.oncomplete = () => resolve(result);
    tx.onerror = () => reject(fail(name, what, tx.error));
    tx.onabort = () => reject(fail(name, what, tx.error ?? "aborted"));
  }).finally(() => db.close());
}

/** The values under `keys` (an Array of strings), in order: a Uint8Array, or
 *  null where there is none. */
export async function idbGet(name, keys) {
  const db = await open(name);
  if (!db) return keys.map(() => null);
  return transact(db, name, "readonly", "cannot read", (store) => {
    const out = keys.map(() => null);
    keys.forEach((k, i) => {
      const r = store.get(k);
      r.onsuccess = () => { if (r.result instanceof Uint8Array) out[i] = r.result; };
    });
    return out;
  });
}

/** Store `values[i]` (Uint8Array) under `keys[i]`; resolves once written. */
export async function idbPut(name, keys, values) {
  const db = await open(name);
  if (!db) return false;
  return transact(db, name, "readwrite", "cannot write", (store) => {
    keys.forEach((k, i) => store.put(values[i], k));
    return true;
  });
}

/** Delete the whole database. */
export function idbDelete(name) {
  return new Promise((resolve, reject) => {
    const idb = globalThis.indexedDB;
    if (!idb) return resolve(false);
    const req = idb.deleteDatabase(name);
    req.onsuccess = () => resolve(true);
    req.onerror = () => reject(fail(name, "cannot delete", req.error));
    req.onblocked = () => resolve(true);
  });
}
