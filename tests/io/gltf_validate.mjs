// Validate GLB files with the Khronos glTF-Validator (npm package `gltf-validator`).
// Usage: node gltf_validate.mjs VALIDATOR_DIR FILE...   Prints one JSON line per file:
// {"file", "errors", "warnings", "infos", "messages": [{code, severity, message, pointer}]}.
import { readFile } from "node:fs/promises";
import { createRequire } from "node:module";
import path from "node:path";

const [dir, ...files] = process.argv.slice(2);
const require = createRequire(path.join(path.resolve(dir), "package.json"));
const validator = require("gltf-validator");
for (const file of files) {
  const bytes = new Uint8Array(await readFile(file));
  const report = await validator.validateBytes(bytes, { maxIssues: 50 });
  const i = report.issues;
  console.log(JSON.stringify({
    file, errors: i.numErrors, warnings: i.numWarnings, infos: i.numInfos,
    messages: i.messages.map((m) => ({ code: m.code, severity: m.severity, message: m.message, pointer: m.pointer })),
  }));
}
