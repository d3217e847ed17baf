// The intersection over union of two closed triangle surfaces, estimated on a voxel grid: a
// cell is inside a surface when its row's ray along x crosses the surface an odd number of
// times before the cell's centre (one ray per row of cells, its crossings sorted once).

/** Default cells per axis of the grid over the union of the two bounding boxes. */
export const GRID = 48;

function bounds(tris) {
  const lo = [Infinity, Infinity, Infinity];
  const hi = [-Infinity, -Infinity, -Infinity];
  for (let i = 0; i < tris.length; i += 3) {
    for (let d = 0; d < 3; d++) {
      lo[d] = Math.min(lo[d], tris[i + d]);
      hi[d] = Math.max(hi[d], tris[i + d]);
    }
  }
  return [lo, hi];
}

/** Uint8Array (n^3), x fastest: 1 where the cell centre is inside the surface ``tris``
 * (Float32Array or Float64Array, 9 numbers per triangle). */
function occupancy(tris, lo, step, n) {
  const rows = Array.from({ length: n * n }, () => []);
  const jitter = [0.5 + 1.3e-4, 0.5 - 2.1e-4]; // off the grid's planes, where edges would count twice
  for (let i = 0; i < tris.length; i += 9) {
    const ay = tris[i + 1], az = tris[i + 2], by = tris[i + 4], bz = tris[i + 5], cy = tris[i + 7], cz = tris[i + 8];
    const j0 = Math.max(0, Math.ceil((Math.min(ay, by, cy) - lo[1]) / step[1] - jitter[0]));
    const j1 = Math.min(n - 1, Math.floor((Math.max(ay, by, cy) - lo[1]) / step[1] - jitter[0]));
    const k0 = Math.max(0, Math.ceil((Math.min(az, bz, cz) - lo[2]) / step[2] - jitter[1]));
    const k1 = Math.min(n - 1, Math.floor((Math.max(az, bz, cz) - lo[2]) / step[2] - jitter[1]));
    const det = (by - ay) * (cz - az) - (cy - ay) * (bz - az);
    if (det === 0) continue;
    for (let k = k0; k <= k1; k++) {
      const z = lo[2] + (k + jitter[1]) * step[2];
      for (let j = j0; j <= j1; j++) {
        const y = lo[1] + (j + jitter[0]) * step[1];
        const u = ((y - ay) * (cz - az) - (cy - ay) * (z - az)) / det;
        const v = ((by - ay) * (z - az) - (y - ay) * (bz - az)) / det;
        if (u < 0 || v < 0 || u + v > 1) continue;
        rows[k * n + j].push(tris[i] + u * (tris[i + 3] - tris[i]) + v * (tris[i + 6] - tris[i]));
      }
    }
  }
  const cells = new Uint8Array(n * n * n);
  rows.forEach((xs, r) => {
    xs.sort((a, b) => a - b);
    let c = 0;
    for (let i = 0; i < n; i++) {
      const x = lo[0] + (i + 0.5) * step[0];
      while (c < xs.length && xs[c] < x) c++;
      cells[r * n + i] = c % 2;
    }
  });
  return cells;
}

/** IoU in [0, 1] of the solids bounded by the triangle soups ``a`` and ``b`` (same frame). */
export function voxelIoU(a, b, n = GRID) {
  const [la, ha] = bounds(a);
  const [lb, hb] = bounds(b);
  const lo = [0, 1, 2].map((d) => Math.min(la[d], lb[d]));
  const step = [0, 1, 2].map((d) => (Math.max(ha[d], hb[d]) - lo[d]) / n || 1);
  const A = occupancy(a, lo, step, n);
  const B = occupancy(b, lo, step, n);
  let inter = 0, union = 0;
  for (let i = 0; i < A.length; i++) { inter += A[i] & B[i]; union += A[i] | B[i]; }
  return union === 0 ? 0 : inter / union;
}

/** The triangle soup (Float32Array, 9 numbers per triangle) of a BufferGeometry. */
export function soup(geometry) {
  const pos = geometry.attributes.position.array;
  const index = geometry.index ? geometry.index.array : null;
  const m = index ? index.length : pos.length / 3;
  const out = new Float32Array(m * 3);
  for (let i = 0; i < m; i++) {
    const v = index ? index[i] : i;
    out[i * 3] = pos[v * 3]; out[i * 3 + 1] = pos[v * 3 + 1]; out[i * 3 + 2] = pos[v * 3 + 2];
  }
  return out;
}
