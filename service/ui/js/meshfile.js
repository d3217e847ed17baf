// A mesh file (OBJ, STL, PLY, GLB) read in the browser with three.js's loaders, for showing the
// query as the service reads it: one BufferGeometry in the file's own coordinates (a GLB's node
// transforms applied, as the service's reader applies them).
import * as THREE from "three";
import { GLTFLoader } from "three/addons/loaders/GLTFLoader.js";
import { OBJLoader } from "three/addons/loaders/OBJLoader.js";
import { PLYLoader } from "three/addons/loaders/PLYLoader.js";
import { STLLoader } from "three/addons/loaders/STLLoader.js";
import { mergeGeometries } from "three/addons/utils/BufferGeometryUtils.js";

/** The lower-case extension of a file name ("" when none). */
export function extension(name) {
  const dot = name.lastIndexOf(".");
  return dot < 0 ? "" : name.slice(dot + 1).toLowerCase();
}

function merged(root) {
  root.updateMatrixWorld(true);
  const parts = [];
  root.traverse((o) => {
    if (o.isMesh) {
      const g = new THREE.BufferGeometry();
      g.setAttribute("position", o.geometry.attributes.position.clone());
      if (o.geometry.index) g.setIndex(o.geometry.index.clone());
      parts.push(g.applyMatrix4(o.matrixWorld).toNonIndexed());
    }
  });
  if (parts.length === 0) throw new Error("the file holds no triangle mesh");
  return mergeGeometries(parts);
}

/** Promise of the BufferGeometry (positions only) of the file ``bytes`` (ArrayBuffer) of ``ext``. */
export async function readMesh(bytes, ext) {
  if (ext === "stl") return new STLLoader().parse(bytes);
  if (ext === "ply") return new PLYLoader().parse(bytes);
  if (ext === "obj") return merged(new OBJLoader().parse(new TextDecoder().decode(bytes)));
  if (ext === "glb") {
    const gltf = await new GLTFLoader().parseAsync(bytes, "");
    return merged(gltf.scene);
  }
  throw new Error(`.${ext} is not a mesh format the console reads (OBJ, STL, PLY, GLB)`);
}
