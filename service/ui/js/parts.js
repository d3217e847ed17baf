// three.js objects of a physics map (the payload of docs/database.md, or the frame=query map of
// POST /v1/match): the surface, the tet mesh's edges, the collision pieces and primitives.
import * as THREE from "three";
import { typed } from "./typed.js";

/** A BufferGeometry of vertices <f8 (n,3)> and faces <i4 (m,3)> (typed-array maps). */
export function surfaceGeometry(vertices, faces) {
  const g = new THREE.BufferGeometry();
  g.setAttribute("position", new THREE.BufferAttribute(Float32Array.from(typed(vertices).values), 3));
  g.setIndex(new THREE.BufferAttribute(Uint32Array.from(typed(faces).values), 1));
  g.computeVertexNormals();
  return g;
}

export function solid(geometry, color, opacity = 1) {
  return new THREE.Mesh(geometry, new THREE.MeshStandardMaterial({
    color, roughness: 0.6, metalness: 0.05, transparent: opacity < 1, opacity,
    side: THREE.DoubleSide, depthWrite: opacity === 1, polygonOffset: true, polygonOffsetFactor: 1,
  }));
}

/** The unique edges of tets <i4 (q,4)> over vertices <f8 (p,3)>, as line segments. */
export function tetEdges(vertices, tets, color = 0x475467) {
  const t = typed(tets).values;
  const seen = new Set();
  const index = [];
  const pairs = [[0, 1], [0, 2], [0, 3], [1, 2], [1, 3], [2, 3]];
  for (let i = 0; i < t.length; i += 4) {
    for (const [a, b] of pairs) {
      const u = Math.min(t[i + a], t[i + b]);
      const v = Math.max(t[i + a], t[i + b]);
      const key = u * 4294967296 + v;
      if (!seen.has(key)) { seen.add(key); index.push(u, v); }
    }
  }
  const g = new THREE.BufferGeometry();
  g.setAttribute("position", new THREE.BufferAttribute(Float32Array.from(typed(vertices).values), 3));
  g.setIndex(index);
  return new THREE.LineSegments(g, new THREE.LineBasicMaterial({ color, transparent: true, opacity: 0.55 }));
}

const PIECE_COLORS = [0xe8590c, 0x2f9e44, 0x1971c2, 0x9c36b5, 0xf08c00, 0x0c8599, 0xc2255c, 0x5c940d];

/** The collision pieces (convex hulls), one colour each. */
export function pieces(collision) {
  const group = new THREE.Group();
  collision.pieces.forEach((p, i) => {
    group.add(solid(surfaceGeometry(p.vertices, p.faces), PIECE_COLORS[i % PIECE_COLORS.length], 0.55));
  });
  return group;
}

function placed(mesh, p) {
  const c = typed(p.center).values;
  mesh.position.set(c[0], c[1], c[2]);
  if (p.rotation) {
    const r = typed(p.rotation).values; // row-major 3 x 3: local -> world
    mesh.setRotationFromMatrix(new THREE.Matrix4().set(
      r[0], r[1], r[2], 0, r[3], r[4], r[5], 0, r[6], r[7], r[8], 0, 0, 0, 0, 1));
  }
  return mesh;
}

/** The primitives (sphere, box, capsule along local z) as wireframes. */
export function primitives(collision) {
  const group = new THREE.Group();
  const material = () => new THREE.MeshBasicMaterial({ color: 0x7048e8, wireframe: true });
  for (const p of collision.primitives) {
    let g;
    if (p.type === "sphere") g = new THREE.SphereGeometry(p.radius, 24, 16);
    else if (p.type === "box") {
      const h = typed(p.half_extents).values;
      g = new THREE.BoxGeometry(2 * h[0], 2 * h[1], 2 * h[2]);
    } else if (p.type === "capsule") {
      g = new THREE.CapsuleGeometry(p.radius, 2 * p.half_height, 8, 24).rotateX(Math.PI / 2); // y -> z
    } else continue;
    group.add(placed(new THREE.Mesh(g, material()), p));
  }
  return group;
}
