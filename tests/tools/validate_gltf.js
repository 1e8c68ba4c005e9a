// Validate a GLB/glTF file with the Khronos glTF validator (npm package gltf-validator).
// Usage: node tests/tools/validate_gltf.js FILE.glb
// Prints the validator's JSON report on stdout; exits 1 when it reports any error.
const fs = require("fs");
const path = require("path");
const validator = require(path.join(process.cwd(), "node_modules", "gltf-validator"));

const file = process.argv[2];
const data = new Uint8Array(fs.readFileSync(file));
validator
  .validateBytes(data, { uri: path.basename(file), maxIssues: 100 })
  .then((report) => {
    process.stdout.write(JSON.stringify(report, null, 2) + "\n");
    process.exit(report.issues.numErrors > 0 ? 1 : 0);
  })
  .catch((err) => {
    process.stderr.write(String(err) + "\n");
    process.exit(2);
  });
