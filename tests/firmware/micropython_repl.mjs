// The WebAssembly MicroPython's REPL on stdin and stdout, byte for byte, as a board's REPL
// is on its serial port.
// usage: node micropython_repl.mjs MICROPYTHON_MJS
import { pathToFileURL } from "node:url";

const [moduleFile] = process.argv.slice(2);
const { loadMicroPython } = await import(pathToFileURL(moduleFile).href);
const mp = await loadMicroPython({ stdout: (bytes) => process.stdout.write(bytes), linebuffer: false });
mp.replInit();
let typed = Promise.resolve();
process.stdin.on("data", (data) => {
  for (const byte of data) {
    typed = typed.then(() => mp.replProcessCharWithAsyncify(byte));
  }
});
process.stdin.on("end", () => typed.then(() => process.exit(0)));
