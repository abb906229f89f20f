// Validate a glTF 2.0 file with Khronos's glTF-Validator (npm package gltf-validator) and print
// its JSON report.  Exit status: 0 = no errors, 1 = the asset has errors, 2 = bad usage/IO.
//   node tools/gltf-validator/validate.js material.glb
"use strict";
const fs = require("fs");
const path = require("path");
const validator = require("gltf-validator");

const file = process.argv[2];
if (!file) {
  console.error("usage: node validate.js FILE.glb");
  process.exit(2);
}
let data;
try {
  data = new Uint8Array(fs.readFileSync(file));
} catch (e) {
  console.error(`${file}: cannot read (${e.message})`);
  process.exit(2);
}
const dir = path.dirname(path.resolve(file));
validator
  .validateBytes(data, {
    uri: path.basename(file),
    maxIssues: 100,
    externalResourceFunction: (uri) =>
      new Promise((resolve, reject) => {
        fs.readFile(path.join(dir, decodeURIComponent(uri)), (err, buf) =>
          err ? reject(err.toString()) : resolve(new Uint8Array(buf)));
      }),
  })
  .then((report) => {
    console.log(JSON.stringify(report, null, 1));
    process.exit(report.issues.numErrors > 0 ? 1 : 0);
  })
  .catch((e) => {
    console.error(`${file}: validator failed (${e})`);
    process.exit(2);
  });
