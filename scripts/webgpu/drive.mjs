// Drives Debian's Chromium headless through playwright-core: opens the page,
// waits (bounded) for examples/webgpu_smoke.rs to fill <pre id="result">, and
// prints what it measured. Usage: node drive.mjs URL TIMEOUT_S USER_DATA_DIR
import { createRequire } from "node:module";
const require = createRequire(process.env.PLAYWRIGHT_CORE_DIR + "/");
const { chromium } = require("playwright-core");

const [url, timeoutS, userDataDir] = process.argv.slice(2);
const args = (process.env.CHROMIUM_FLAGS || "").split(/\s+/).filter(Boolean);
const ctx = await chromium.launchPersistentContext(userDataDir, {
  executablePath: process.env.CHROMIUM || "/usr/bin/chromium",
  headless: true,
  args,
  timeout: 60_000,
});
let code = 1;
try {
  const page = await ctx.newPage();
  page.on("console", (m) => { if (m.type() === "error" || m.type() === "warning") console.error(`console.${m.type()}: ${m.text()}`); });
  page.on("pageerror", (e) => console.error(`pageerror: ${e.message}`));
  await page.goto(url);
  await page.waitForFunction(() => document.getElementById("result")?.textContent.length > 0, null,
                             { timeout: Number(timeoutS) * 1000, polling: 250 });
  const adapter = await page.textContent("#adapter");
  const text = await page.textContent("#result");
  if (adapter) console.log(`browser adapter: ${adapter}`);
  console.log(`result: ${text}`);
  code = JSON.parse(text).ok === true ? 0 : 1;
} catch (e) {
  console.error(`webgpu_test: ${e.message.split("\n")[0]}`);
} finally {
  await ctx.close();
}
process.exit(code);
