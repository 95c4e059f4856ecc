// Runs the original MoveNet MultiPose TF.js graph model on the pure-JS CPU
// backend of @tensorflow/tfjs (offline, no native binaries) and writes its raw
// head tensors and its own decoded output, for check_movenet.py.
//   usage: node movenet_tfjs.js MODEL.json INPUT.u8 COUNT OUTDIR
// INPUT.u8: COUNT images of 256x256x3 RGB bytes, back to back. Writes
// OUTDIR/<i>_<head>.f32 (NHWC float32, little-endian) for the six heads and
// OUTDIR/<i>_final.f32 ([1,6,56], the model's own decoder).
const fs = require('fs');
const path = require('path');
const tf = require('@tensorflow/tfjs');

const HEADS = {
  center: 'StatefulPartitionedCall/Sigmoid',
  keypoint_heatmap: 'StatefulPartitionedCall/Sigmoid_1',
  keypoint_regression: 'StatefulPartitionedCall/kpt_regress_0/conv2d_8/BiasAdd',
  keypoint_offset: 'StatefulPartitionedCall/kpt_offset_0/conv2d_9/BiasAdd',
  box_scale: 'StatefulPartitionedCall/box_scale_0/conv2d_5/BiasAdd',
  box_offset: 'StatefulPartitionedCall/box_offset_0/conv2d_6/BiasAdd',
  final: 'Identity',
};

async function main() {
  const [modelPath, inputPath, countArg, outDir] = process.argv.slice(2);
  await tf.setBackend('cpu');
  const json = JSON.parse(fs.readFileSync(modelPath, 'utf8'));
  const dir = path.dirname(modelPath);
  const specs = [];
  const shards = [];
  for (const group of json.weightsManifest) {
    specs.push(...group.weights);
    for (const p of group.paths) shards.push(fs.readFileSync(path.join(dir, p)));
  }
  const all = Buffer.concat(shards);
  const weightData = all.buffer.slice(all.byteOffset, all.byteOffset + all.byteLength);
  const model = await tf.loadGraphModel(tf.io.fromMemory({
    modelTopology: json.modelTopology, weightSpecs: specs, weightData,
    format: json.format, generatedBy: json.generatedBy, convertedBy: json.convertedBy,
  }));
  const count = Number(countArg);
  const side = 256;
  const bytes = fs.readFileSync(inputPath);
  if (bytes.length !== count * side * side * 3) throw new Error('input size');
  fs.mkdirSync(outDir, { recursive: true });
  const names = Object.keys(HEADS);
  for (let i = 0; i < count; i++) {
    const px = Int32Array.from(bytes.subarray(i * side * side * 3, (i + 1) * side * side * 3));
    const input = tf.tensor4d(px, [1, side, side, 3], 'int32');
    const outs = model.execute({ input }, names.map((n) => HEADS[n]));
    for (let k = 0; k < names.length; k++) {
      const data = await outs[k].data();
      fs.writeFileSync(path.join(outDir, `${i}_${names[k]}.f32`),
        Buffer.from(new Float32Array(data).buffer));
      outs[k].dispose();
    }
    input.dispose();
  }
  console.log(`tfjs ${tf.version.tfjs} backend ${tf.getBackend()}: ${count} inputs`);
}

main().catch((e) => { console.error(e); process.exit(1); });
