// Runs a check script under the WebAssembly MicroPython with the firmware on its path.
// usage: node micropython_runner.mjs MICROPYTHON_MJS FIRMWARE_DIR SCRIPT
import { readFileSync, readdirSync } from "node:fs";
import { join } from "node:path";
import { pathToFileURL } from "node:url";

const [moduleFile, firmwareDir, scriptFile] = process.argv.slice(2);
const { loadMicroPython } = await import(pathToFileURL(moduleFile).href);
const mp = await loadMicroPython({
  stdout: (line) => process.stdout.write(line + "\n"),
  stderr: (line) => process.stderr.write(line + "\n"),
});
mp.FS.mkdir("/lib");
mp.FS.mkdir("/lib/firmware");
for (const name of readdirSync(firmwareDir).filter((n) => n.endsWith(".py"))) {
  mp.FS.writeFile("/lib/firmware/" + name, readFileSync(join(firmwareDir, name)));
}
try {
  mp.runPython("import sys\nsys.path.insert(0, '/lib')\n" + readFileSync(scriptFile, "utf8"));
} catch (error) {
  process.stderr.write(String(error) + "\n");
  process.exit(1);
}
