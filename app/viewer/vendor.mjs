// Re-vendors the three.js files the viewer page serves into app/viewer/static/vendor (committed, shipped in the
// Python package): only to move to another three.js version. The page never loads anything from a CDN.
//   npm pack three@0.187.0 && tar xzf three-0.187.0.tgz && node app/viewer/vendor.mjs package
import { copyFileSync, mkdirSync, readFileSync, rmSync, writeFileSync } from 'node:fs';
import { dirname, join, resolve } from 'node:path';
import { fileURLToPath } from 'node:url';

const here = dirname(fileURLToPath(import.meta.url));
if (process.argv.length !== 3) {
  console.error('usage: node app/viewer/vendor.mjs UNPACKED_THREE_PACKAGE_DIR');
  process.exit(2);
}
const three = resolve(process.argv[2]);
const out = join(here, 'static', 'vendor');
const files = {
  'three.module.js': 'build/three.module.js',
  'three.core.js': 'build/three.core.js',
  'addons/loaders/GLTFLoader.js': 'examples/jsm/loaders/GLTFLoader.js',
  'addons/utils/BufferGeometryUtils.js': 'examples/jsm/utils/BufferGeometryUtils.js',
  'addons/utils/SkeletonUtils.js': 'examples/jsm/utils/SkeletonUtils.js',
  'addons/controls/OrbitControls.js': 'examples/jsm/controls/OrbitControls.js',
  'LICENSE': 'LICENSE',
};
const version = JSON.parse(readFileSync(join(three, 'package.json'), 'utf8')).version;
rmSync(out, { recursive: true, force: true });
for (const [dst, src] of Object.entries(files)) {
  mkdirSync(dirname(join(out, dst)), { recursive: true });
  copyFileSync(join(three, src), join(out, dst));
}
writeFileSync(join(out, 'VERSION'), `three ${version}\n`);
console.log(`vendored three ${version}: ${Object.keys(files).length} files into ${out}`);
