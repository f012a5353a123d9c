#!/usr/bin/env node
// Validate GLB files with the Khronos glTF validator; prints one JSON report per file, as a JSON
// array on stdout.  Usage: node validate.mjs FILE.glb [FILE.glb ...]
import { readFile } from "node:fs/promises";
import validator from "gltf-validator";

const reports = [];
for (const path of process.argv.slice(2)) {
  const data = new Uint8Array(await readFile(path));
  const report = await validator.validateBytes(data, { uri: path, maxIssues: 500 });
  reports.push(report);
}
process.stdout.write(JSON.stringify(reports));
