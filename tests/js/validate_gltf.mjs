// Validate a glTF/GLB file with the Khronos glTF-Validator and print its JSON report on stdout.
// Usage: node tests/js/validate_gltf.mjs FILE
import { readFile } from "node:fs/promises";
import path from "node:path";
import { validateBytes } from "gltf-validator";

const file = process.argv[2];
if (!file) {
  console.error("usage: node validate_gltf.mjs FILE.glb|FILE.gltf");
  process.exit(2);
}
const data = new Uint8Array(await readFile(file));
const report = await validateBytes(data, {
  uri: path.basename(file),
  maxIssues: 0,
  writeTimestamp: false,
  externalResourceFunction: (uri) =>
    readFile(path.resolve(path.dirname(file), decodeURIComponent(uri))).then((b) => new Uint8Array(b)),
});
process.stdout.write(JSON.stringify(report, null, 1));
