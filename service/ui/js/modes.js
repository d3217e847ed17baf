// The animation of one deformation mode: the tet vertices move by a sin(2 pi t / PERIOD) phi,
// phi the mode's shape <f4|f8 (k, p, 3)> at the tet vertices; the surface follows through the
// payload's barycentric link (modes.sound.link: the tet of each surface vertex and its weights).
import { typed } from "./typed.js";

/** Seconds per cycle on screen: every mode is shown slowed down to the same visible rate. */
export const PERIOD = 1.2;
/** Largest displacement, as a fraction of the bounding-box diagonal. */
export const AMPLITUDE = 0.06;

export class ModeAnimation {
  /** physics: a decoded payload; surface, edges: the Mesh and LineSegments built from it. */
  constructor(physics, surface, edges) {
    this.shapes = typed(physics.modes.shapes); // (k, p, 3)
    this.frequencies = Array.from(typed(physics.modes.frequencies_hz).values);
    this.tets = typed(physics.tets.tets).values;
    const link = physics.modes.sound.link;
    this.linkTets = typed(link.tets).values;
    this.linkWeights = typed(link.weights).values;
    this.surface = surface;
    this.edges = edges;
    this.restSurface = surface.geometry.attributes.position.array.slice();
    this.restTets = edges.geometry.attributes.position.array.slice();
    surface.geometry.computeBoundingBox();
    this.diagonal = surface.geometry.boundingBox.max.distanceTo(surface.geometry.boundingBox.min);
    this.mode = null;
  }

  get count() {
    return this.shapes.shape[0];
  }

  /** Animate mode ``i`` (0-based), or none (null): the rest shape. */
  select(i) {
    this.mode = i;
    if (i === null) { this.apply(0); return; }
    const p = this.shapes.shape[1];
    const phi = this.shapes.values.subarray(i * p * 3, (i + 1) * p * 3);
    let peak = 0;
    for (let j = 0; j < phi.length; j += 3) peak = Math.max(peak, Math.hypot(phi[j], phi[j + 1], phi[j + 2]));
    const scale = peak > 0 ? (AMPLITUDE * this.diagonal) / peak : 0;
    this.tetDisp = Float32Array.from(phi, (x) => x * scale);
    const n = this.linkTets.length;
    this.surfDisp = new Float32Array(n * 3);
    for (let v = 0; v < n; v++) {
      const t = this.linkTets[v];
      for (let c = 0; c < 4; c++) {
        const w = this.linkWeights[v * 4 + c];
        const node = this.tets[t * 4 + c];
        for (let d = 0; d < 3; d++) this.surfDisp[v * 3 + d] += w * this.tetDisp[node * 3 + d];
      }
    }
  }

  /** Place the vertices at ``a`` times the displacement (a in [-1, 1]). */
  apply(a) {
    const put = (mesh, rest, disp) => {
      const pos = mesh.geometry.attributes.position;
      for (let j = 0; j < rest.length; j++) pos.array[j] = rest[j] + (disp ? a * disp[j] : 0);
      pos.needsUpdate = true;
    };
    put(this.surface, this.restSurface, this.mode === null ? null : this.surfDisp);
    put(this.edges, this.restTets, this.mode === null ? null : this.tetDisp);
    this.surface.geometry.computeVertexNormals();
  }

  /** The per-frame callback of the Viewer. */
  tick(seconds) {
    if (this.mode !== null) this.apply(Math.sin((2 * Math.PI * seconds) / PERIOD));
  }
}
