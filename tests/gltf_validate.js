// gltf_validate.js FILE.glb - runs Khronos' glTF validator (npm gltf-validator, installed
// into build/npm by `make gltf-validator`) on one file; prints its report and exits 1 when
// it finds an error or a warning. Used by tests/test_gltf.c where node and the validator
// are present.
const path = require('path');
const fs = require('fs');
const validator = require(path.join(__dirname, '..', 'build', 'npm', 'node_modules',
                                    'gltf-validator'));
const bytes = new Uint8Array(fs.readFileSync(process.argv[2]));
validator.validateBytes(bytes).then((report) => {
    const i = report.issues;
    console.log(`${process.argv[2]}: ${i.numErrors} errors, ${i.numWarnings} warnings, ` +
                `${i.numInfos} infos, ${i.numHints} hints`);
    for (const m of i.messages)
        console.log(`  ${m.severity} ${m.code} ${m.pointer || ''}: ${m.message}`);
    process.exit(i.numErrors || i.numWarnings ? 1 : 0);
}).catch((e) => {
    console.error(e);
    process.exit(2);
});
