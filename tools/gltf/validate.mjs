// Validates glTF files with the Khronos glTF validator (gltf-validator, pinned in
// package-lock.json) and prints its verdict per file: the counts of errors, warnings,
// infos and hints, and every error and warning with its code and place. Exits 1 when a
// file has an error or cannot be read, 2 when no file is given; warnings do not fail.
// Usage: node validate.mjs FILE.glb [FILE.gltf ...]
import { readFile } from 'node:fs/promises';
import path from 'node:path';
import validator from 'gltf-validator';

const files = process.argv.slice(2);
if (files.length === 0) {
  console.error('usage: node validate.mjs FILE.glb [FILE.gltf ...]');
  process.exit(2);
}

let failed = false;
for (const file of files) {
  try {
    const bytes = new Uint8Array(await readFile(file));
    const report = await validator.validateBytes(bytes, {
      uri: path.basename(file),
      maxIssues: 100,
      // Buffers and images a .gltf names are read from beside it.
      externalResourceFunction: (uri) =>
        readFile(path.join(path.dirname(file), decodeURIComponent(uri))).then(
          (b) => new Uint8Array(b)),
    });
    const n = report.issues;
    console.log(`${file}: ${n.numErrors} errors, ${n.numWarnings} warnings, ` +
                `${n.numInfos} infos, ${n.numHints} hints (gltf-validator ${report.validatorVersion})`);
    for (const m of n.messages) {
      // Severity 0 is an error, 1 a warning.
      if (m.severity <= 1) {
        console.log(`  ${m.severity === 0 ? 'error' : 'warning'} ${m.code} at ${m.pointer ?? m.offset}: ${m.message}`);
      }
    }
    if (n.numErrors > 0) failed = true;
  } catch (e) {
    console.log(`${file}: cannot validate: ${e.message ?? e}`);
    failed = true;
  }
}
process.exit(failed ? 1 : 0);
