// Copies the three.js files the viewer page serves from node_modules into app/viewer/static/vendor.
// Run after `npm ci` (as `npm run vendor`); the page never loads anything from a CDN.
import { copyFileSync, mkdirSync, readFileSync, rmSync, writeFileSync } from 'node:fs';
import { dirname, join } from 'node:path';
import { fileURLToPath } from 'node:url';

const here = dirname(fileURLToPath(import.meta.url));
const three = join(here, '..', '..', 'node_modules', 'three');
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
