// Validates a .glb/.gltf with the Khronos glTF-Validator; prints the report JSON.
// Exit 0 only with 0 errors and 0 warnings (infos/hints are reported, not fatal).
import { readFile } from 'node:fs/promises';
import path from 'node:path';
import validator from 'gltf-validator';

const file = process.argv[2];
if (!file) { console.error('usage: node validate_gltf.mjs FILE.glb|FILE.gltf'); process.exit(2); }
const dir = path.dirname(file);
try {
  const report = await validator.validateBytes(new Uint8Array(await readFile(file)), {
    uri: path.basename(file),
    maxIssues: 200,
    // External buffers/images of a .gltf resolve next to the file.
    externalResourceFunction: (uri) => readFile(path.join(dir, decodeURIComponent(uri))).then((b) => new Uint8Array(b)),
  });
  console.log(JSON.stringify(report, null, 2));
  const { numErrors, numWarnings } = report.issues;
  process.exit(numErrors === 0 && numWarnings === 0 ? 0 : 1);
} catch (e) {
  console.error(`${file}: validator failed: ${e}`);
  process.exit(2);
}
