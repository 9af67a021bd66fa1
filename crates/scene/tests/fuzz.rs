//! Fuzzing campaigns of the scene files sitecast reads back (scene.glb, scene.obj,
//! objects.csv) and of the meshes `mesh --add-mesh` brings in (OBJ through tobj, glTF and glb
//! through gltf) (issue 15; `make fuzz` runs them with 10⁶ inputs each, `make test` with the
//! default few thousand). The readers take a path: each input is written to a private folder,
//! which must hold nothing else afterwards (the readers write nothing).

use nalgebra::Point3;
use sitecast_fuzzing::{Campaign, Scratch};
use sitecast_geo::LocalFrame;
use sitecast_scene::io::{
    read_added_mesh, read_glb, read_obj, read_objects_csv, write_glb, write_obj, write_objects_csv,
};
use sitecast_scene::mesh::{Mesh, ObjectInfo, ObjectKind, Scene};

const ORIGIN: [f64; 3] = [628000.123, 6848000.456, 172.5];

/// A terrain quad, a building triangle sharing a vertex with it and an added triangle.
fn scene() -> Scene {
    let object = |id: u32, kind: ObjectKind| ObjectInfo {
        id,
        kind,
        source: "site, \"small\".gpkg".into(),
        feature_id: (kind == ObjectKind::Building).then(|| format!("BATIMENT{id:04}")),
        base_z: Some(170.25),
        top_z: Some(176.0 + f64::from(id)),
        footprint_area_m2: (kind == ObjectKind::Building).then_some(123.456789),
    };
    Scene {
        crs: "EPSG:2154".into(),
        origin: ORIGIN,
        mesh: Mesh {
            positions: vec![
                [-15.5, -12.25, -2.0],
                [15.5, -12.25, 1.5],
                [15.5, 14.0, 3.25],
                [-15.5, 14.0, 0.0],
                [1.0, 2.0, 3.0],
                [2.0, 2.0, 8.0],
                [0.5, 0.25, 0.125],
            ],
            triangles: vec![[0, 1, 2], [0, 2, 3], [4, 5, 2], [6, 4, 5]],
            triangle_ids: vec![1, 1, 2, 3],
        },
        objects: vec![
            object(1, ObjectKind::Terrain),
            object(2, ObjectKind::Building),
            object(3, ObjectKind::Added),
        ],
    }
}

/// The files the writers make of [`scene`]: glb, obj and objects.csv.
fn written() -> [Vec<u8>; 3] {
    let dir = tempfile::tempdir().unwrap();
    let s = scene();
    let (glb, obj, csv) = (
        dir.path().join("scene.glb"),
        dir.path().join("scene.obj"),
        dir.path().join("objects.csv"),
    );
    write_glb(&s, &glb).unwrap();
    write_obj(&s, &obj).unwrap();
    write_objects_csv(&s.objects, &csv).unwrap();
    [glb, obj, csv].map(|p| std::fs::read(p).unwrap())
}

/// One triangle as glTF JSON with its buffer inline (positions, then u16 indices).
const TRIANGLE_GLTF: &str = r#"{"asset": {"version": "2.0"}, "scene": 0,
 "scenes": [{"nodes": [0]}],
 "nodes": [{"mesh": 0, "translation": [1.0, 2.0, 3.0], "scale": [2, 2, 2]}],
 "meshes": [{"primitives": [{"attributes": {"POSITION": 0}, "indices": 1, "mode": 4}]}],
 "accessors": [
  {"bufferView": 0, "componentType": 5126, "count": 3, "type": "VEC3", "min": [0, 0, 0], "max": [1, 1, 0]},
  {"bufferView": 1, "componentType": 5123, "count": 3, "type": "SCALAR"}],
 "bufferViews": [{"buffer": 0, "byteOffset": 0, "byteLength": 36},
                 {"buffer": 0, "byteOffset": 36, "byteLength": 6}],
 "buffers": [{"byteLength": 44, "uri": "data:application/octet-stream;base64,AAAAAAAAAAAAAAAAAACAPwAAAAAAAAAAAAAAAAAAgD8AAAAAAAABAAIAAAA="}]
}"#;

const MAST_OBJ: &str = "# a mast\nmtllib mast.mtl\no mast\nv 0 0 0\nv 1 0 0\nv 0 0 30\nv 0 1 30\n\
vn 0 0 1\nvt 0.5 0.5\nusemtl steel\nf 1/1/1 2/1/1 3/1/1\nf 1 3 4\nf 1 1 2\ng top\nf -1 -2 -3 -4\n";

const OBJ_TOKENS: &[&str] = &[
    "v ",
    "vn ",
    "vt ",
    "f ",
    "o ",
    "g ",
    "l ",
    "p ",
    "s 1",
    "usemtl ",
    "mtllib ",
    "/",
    "//",
    "-1",
    "0",
    "\n",
    "\\\n",
    "#",
    " sitecast scene: crs ",
    " origin ",
    "(z up)",
    "object_",
];

fn frame() -> LocalFrame {
    LocalFrame::at(Point3::from(ORIGIN))
}

#[test]
fn fuzz_scene_glb() {
    let [glb, ..] = written();
    let scratch = Scratch::new();
    Campaign::new("scene.glb", vec![glb])
        .dictionary(&[
            "glTF",
            "JSON",
            "BIN\0",
            "\"extras\"",
            "\"origin\"",
            "\"crs\"",
            "\"_FEATURE_ID_0\"",
            "\"EXT_mesh_features\"",
            "\"accessors\"",
            "\"bufferViews\"",
            "\"byteLength\"",
            "\"byteOffset\"",
            "\"count\"",
            "\"componentType\"",
            "5126",
            "5125",
            "5123",
            "\"translation\"",
            "null",
        ])
        .run(|input| {
            let path = scratch.write("scene.glb", input);
            let result = read_glb(&path);
            scratch.assert_only(&["scene.glb"]);
            result
        })
        .assert_clean();
}

#[test]
fn fuzz_scene_obj() {
    let [_, obj, _] = written();
    let scratch = Scratch::new();
    Campaign::new("scene.obj", vec![obj])
        .dictionary(OBJ_TOKENS)
        .run(|input| {
            let path = scratch.write("scene.obj", input);
            let result = read_obj(&path);
            scratch.assert_only(&["scene.obj"]);
            result
        })
        .assert_clean();
}

#[test]
fn fuzz_objects_csv() {
    let [.., csv] = written();
    let scratch = Scratch::new();
    Campaign::new("objects.csv", vec![csv])
        .dictionary(&[
            "id",
            "kind",
            "source",
            "feature_id",
            "base_z",
            "top_z",
            "footprint_area_m2",
            "terrain",
            "building",
            "added",
            ",",
            "\"",
            "\"\"",
            "\n",
            "\r\n",
        ])
        .run(|input| {
            let path = scratch.write("objects.csv", input);
            let result = read_objects_csv(&path);
            scratch.assert_only(&["objects.csv"]);
            result
        })
        .assert_clean();
}

#[test]
fn fuzz_added_obj() {
    let [_, obj, _] = written();
    let scratch = Scratch::new();
    let at = [628100.0, 6848050.0, 170.0];
    Campaign::new("added.obj", vec![MAST_OBJ.as_bytes().to_vec(), obj])
        .dictionary(OBJ_TOKENS)
        .run(|input| {
            let path = scratch.write("mast.obj", input);
            let result = read_added_mesh(&path, at, &frame(), 7);
            scratch.assert_only(&["mast.obj"]);
            result
        })
        .assert_clean();
}

#[test]
fn fuzz_added_gltf() {
    let [glb, ..] = written();
    let scratch = Scratch::new();
    let at = [628000.123, 6848000.456, 172.5];
    Campaign::new("added.gltf", vec![TRIANGLE_GLTF.as_bytes().to_vec(), glb])
        .dictionary(&[
            "\"nodes\"",
            "\"mesh\"",
            "\"children\"",
            "[0]",
            "[0, 0]",
            "\"matrix\"",
            "\"rotation\"",
            "\"scale\"",
            "\"translation\"",
            "\"indices\"",
            "\"mode\"",
            "\"POSITION\"",
            "\"count\"",
            "\"byteStride\"",
            "\"byteOffset\"",
            "\"byteLength\"",
            "\"componentType\"",
            "5126",
            "5125",
            "5121",
            "\"sparse\"",
            "\"uri\"",
            "\"other.bin\"",
            "null",
        ])
        .run(|input| {
            // glb is told by its magic, glTF JSON by its extension.
            let name = if input.starts_with(b"glTF") {
                "bridge.glb"
            } else {
                "bridge.gltf"
            };
            let path = scratch.write(name, input);
            let result = read_added_mesh(&path, at, &frame(), 4);
            scratch.assert_only(&["bridge.glb", "bridge.gltf"]);
            result
        })
        .assert_clean();
}
