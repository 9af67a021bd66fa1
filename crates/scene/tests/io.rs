//! Scene files: round trips through glb, obj and objects.csv, structure of the glb as glTF
//! readers see it, bad files, atomic writes, added meshes.

use std::path::Path;

use nalgebra::Point3;
use serde_json::{json, Value};
use sitecast_geo::LocalFrame;
use sitecast_scene::error::SceneError;
use sitecast_scene::io::{
    load_scene, read_added_mesh, read_glb, read_obj, read_objects_csv, write_glb, write_obj,
    write_objects_csv, write_scene_json, FeatureNote, SceneSummary, FEATURE_ID_ATTRIBUTE,
};
use sitecast_scene::mesh::{Mesh, ObjectInfo, ObjectKind, Scene};

/// Lambert-93 magnitudes, with digits an f32 could not hold.
const ORIGIN: [f64; 3] = [628000.123, 6848000.456, 172.5];

fn object(id: u32, kind: ObjectKind) -> ObjectInfo {
    ObjectInfo {
        id,
        kind,
        source: "site, \"small\".gpkg".into(),
        feature_id: (kind == ObjectKind::Building).then(|| format!("BATIMENT{id:04}")),
        base_z: Some(170.25),
        top_z: Some(176.0 + f64::from(id) / 3.0),
        footprint_area_m2: (kind == ObjectKind::Building).then_some(123.456789),
    }
}

/// A terrain quad and a box-ish building sharing a vertex with it (so the glb must duplicate
/// it), plus a lone triangle of an added object; coordinates with fractions f32 rounds.
fn scene() -> Scene {
    let positions = vec![
        [-1500.3, -1200.7, -2.1],
        [1500.3, -1200.7, 1.9],
        [1500.3, 1400.1, 3.3],
        [-1500.3, 1400.1, 0.1],
        [10.1, 20.2, 3.3],
        [20.2, 20.2, 8.4],
        [10.1, 30.3, 8.4],
        [0.1, 0.2, 0.3],
        [0.4, 0.5, 0.6],
    ];
    Scene {
        crs: "EPSG:2154".into(),
        origin: ORIGIN,
        mesh: Mesh {
            positions,
            // The building's first triangle reuses terrain vertex 2.
            triangles: vec![[0, 1, 2], [0, 2, 3], [4, 5, 6], [2, 5, 4], [7, 8, 4]],
            triangle_ids: vec![1, 1, 2, 2, 3],
        },
        objects: vec![
            object(1, ObjectKind::Terrain),
            object(2, ObjectKind::Building),
            object(3, ObjectKind::Added),
        ],
    }
}

/// The corner positions and id of every triangle, the comparison that ignores vertex
/// sharing (which the formats may change).
fn corners(mesh: &Mesh) -> Vec<([[f32; 3]; 3], u32)> {
    mesh.triangles
        .iter()
        .zip(&mesh.triangle_ids)
        .map(|(t, &id)| (t.map(|v| mesh.positions[v as usize]), id))
        .collect()
}

fn assert_names(err: &SceneError, path: &Path) {
    let text = err.to_string();
    assert!(
        text.contains(&path.display().to_string()),
        "error does not name '{}': {text}",
        path.display()
    );
}

#[test]
fn glb_round_trip_keeps_ids_positions_and_the_exact_origin() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("scene.glb");
    let original = scene();
    write_glb(&original, &path).unwrap();
    let back = read_glb(&path).unwrap();
    assert_eq!(back.origin, ORIGIN);
    assert_eq!(back.crs, "EPSG:2154");
    assert_eq!(back.mesh.triangle_ids, original.mesh.triangle_ids);
    assert_eq!(corners(&back.mesh), corners(&original.mesh));
    // Vertex 2 (terrain and building) and vertex 4 (building and added) were duplicated.
    assert_eq!(back.mesh.vertex_count(), original.mesh.vertex_count() + 2);
    // No objects.csv beside it: ids only.
    let kinds: Vec<_> = back.objects.iter().map(|o| (o.id, o.kind)).collect();
    assert_eq!(
        kinds,
        vec![
            (1, ObjectKind::Terrain),
            (2, ObjectKind::Added),
            (3, ObjectKind::Added)
        ]
    );
}

#[test]
fn glb_is_valid_gltf_with_bounds_feature_ids_and_y_up() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("scene.glb");
    let original = scene();
    write_glb(&original, &path).unwrap();
    let bytes = std::fs::read(&path).unwrap();
    assert_eq!(bytes.len() % 4, 0);
    let gltf = gltf::Gltf::from_slice(&bytes).expect("the gltf crate validates the file");
    assert!(gltf.extensions_used().any(|e| e == "EXT_mesh_features"));
    let node = gltf.nodes().next().unwrap();
    let primitive = node.mesh().unwrap().primitives().next().unwrap();
    let position = primitive.get(&gltf::Semantic::Positions).unwrap();
    let (min, max) = (position.min().unwrap(), position.max().unwrap());
    // glTF y = our z (up), glTF z = −(our y).
    assert_eq!(min[1].as_f64().unwrap(), f64::from(-2.1f32));
    assert_eq!(max[1].as_f64().unwrap(), f64::from(8.4f32));
    assert_eq!(min[2].as_f64().unwrap(), -f64::from(1400.1f32));
    assert_eq!(max[2].as_f64().unwrap(), f64::from(1200.7f32));
    let ids = primitive
        .get(&gltf::Semantic::Extras(FEATURE_ID_ATTRIBUTE[1..].into()))
        .expect("_FEATURE_ID_0");
    assert_eq!(ids.data_type(), gltf::accessor::DataType::F32);
    assert_eq!(ids.count(), position.count());
    // The gltf crate exposes extension objects only with its "extensions" feature: read the
    // JSON chunk itself.
    let json_text = {
        let len = u32::from_le_bytes(bytes[12..16].try_into().unwrap()) as usize;
        String::from_utf8(bytes[20..20 + len].to_vec()).unwrap()
    };
    let document: Value = serde_json::from_str(&json_text).unwrap();
    let ext = &document["meshes"][0]["primitives"][0]["extensions"]["EXT_mesh_features"];
    assert_eq!(ext["featureIds"][0]["attribute"], 0);
    assert_eq!(ext["featureIds"][0]["featureCount"], 3);
    // The origin's f64 digits are in the JSON text: the node translation (y-up) and extras.
    assert_eq!(
        document["nodes"][0]["translation"],
        json!([628000.123, 172.5, -6848000.456])
    );
    assert_eq!(
        document["nodes"][0]["extras"],
        json!({"crs": "EPSG:2154", "origin": ORIGIN})
    );
    assert_eq!(document["asset"]["extras"]["origin"], json!(ORIGIN));
    // Positions through a plain glTF reader: up is +y.
    let blob = gltf.blob.as_deref();
    let reader = primitive.reader(|_| blob);
    let first: Vec<[f32; 3]> = reader.read_positions().unwrap().collect();
    assert_eq!(first[0], [-1500.3, -2.1, 1200.7]);
    let all_ids: Vec<f32> = gltf::accessor::Iter::<f32>::new(ids, |_| blob)
        .unwrap()
        .collect();
    assert!(all_ids.iter().all(|&v| v == 1.0 || v == 2.0 || v == 3.0));
}

#[test]
fn obj_round_trip_keeps_ids_positions_and_the_exact_origin() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("scene.obj");
    let original = scene();
    write_obj(&original, &path).unwrap();
    let text = std::fs::read_to_string(&path).unwrap();
    assert!(text.starts_with(
        "# sitecast scene: crs EPSG:2154 origin 628000.123 6848000.456 172.5 (z up)\n"
    ));
    assert!(text.contains("\no object_2\n"));
    let back = read_obj(&path).unwrap();
    assert_eq!(back.origin, ORIGIN);
    assert_eq!(back.crs, "EPSG:2154");
    // The triangles are already grouped by id, so their order is kept.
    assert_eq!(back.mesh.triangle_ids, original.mesh.triangle_ids);
    assert_eq!(corners(&back.mesh), corners(&original.mesh));
}

#[test]
fn obj_groups_interleaved_ids() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("scene.obj");
    let mut original = scene();
    original.mesh.triangle_ids = vec![2, 1, 2, 1, 3];
    write_obj(&original, &path).unwrap();
    let back = read_obj(&path).unwrap();
    let mut expected = corners(&original.mesh);
    expected.sort_by_key(|c| c.1);
    assert_eq!(corners(&back.mesh), expected);
}

#[test]
fn objects_csv_round_trip_with_quoting() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("objects.csv");
    let mut objects = scene().objects;
    objects[1].feature_id = Some("a \"quoted\", multi\nline id".into());
    objects[2].feature_id = Some(String::new());
    objects[2].source = String::new();
    write_objects_csv(&objects, &path).unwrap();
    let text = std::fs::read_to_string(&path).unwrap();
    assert!(text.starts_with("id,kind,source,feature_id,base_z,top_z,footprint_area_m2\n"));
    assert!(text.contains("1,terrain,\"site, \"\"small\"\".gpkg\",,170.25,"));
    assert_eq!(read_objects_csv(&path).unwrap(), objects);
}

#[test]
fn objects_csv_errors_name_the_file_and_line() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("objects.csv");
    let header = "id,kind,source,feature_id,base_z,top_z,footprint_area_m2\n";
    for (body, expected) in [
        (
            "1,terrain,a,,1,2,\n1,building,b,,1,2,3\n",
            "line 3: object id 1 appears twice",
        ),
        ("0,terrain,a,,1,2,\n", "reserved"),
        ("2,tree,a,,1,2,\n", "kind 'tree'"),
        ("2,added,a,,nan,2,\n", "base_z 'nan'"),
        ("2,added,a,,1,2\n", "6 fields"),
    ] {
        std::fs::write(&path, format!("{header}{body}")).unwrap();
        let err = read_objects_csv(&path).unwrap_err();
        assert_names(&err, &path);
        assert!(err.to_string().contains(expected), "{err}");
    }
    std::fs::write(&path, "id,kind\n").unwrap();
    assert!(read_objects_csv(&path)
        .unwrap_err()
        .to_string()
        .contains("header"));
}

#[test]
fn load_scene_reads_a_folder_with_its_object_table() {
    let dir = tempfile::tempdir().unwrap();
    let original = scene();
    write_glb(&original, &dir.path().join("scene.glb")).unwrap();
    write_obj(&original, &dir.path().join("scene.obj")).unwrap();
    write_objects_csv(&original.objects, &dir.path().join("objects.csv")).unwrap();
    let from_dir = load_scene(dir.path()).unwrap();
    assert_eq!(from_dir.objects, original.objects);
    assert_eq!(from_dir.origin, ORIGIN);
    assert_eq!(corners(&from_dir.mesh), corners(&original.mesh));
    let from_obj = load_scene(&dir.path().join("scene.obj")).unwrap();
    assert_eq!(from_obj.objects, original.objects);
    // An object table that lacks an id of the mesh is refused, naming the table.
    write_objects_csv(&original.objects[..2], &dir.path().join("objects.csv")).unwrap();
    let err = load_scene(dir.path()).unwrap_err();
    assert_names(&err, &dir.path().join("objects.csv"));
    assert!(err.to_string().contains("object id 3"), "{err}");
    // A folder without scene.glb.
    let empty = tempfile::tempdir().unwrap();
    assert_names(&load_scene(empty.path()).unwrap_err(), empty.path());
}

/// A GLB container around a JSON document and a binary chunk (both padded).
fn glb_bytes(document: &Value, mut bin: Vec<u8>) -> Vec<u8> {
    let mut text = document.to_string().into_bytes();
    while text.len() % 4 != 0 {
        text.push(b' ');
    }
    while bin.len() % 4 != 0 {
        bin.push(0);
    }
    let total = 28 + text.len() + bin.len();
    let mut out = b"glTF".to_vec();
    for word in [2, total as u32, text.len() as u32, 0x4E4F_534A] {
        out.extend_from_slice(&word.to_le_bytes());
    }
    out.extend_from_slice(&text);
    for word in [bin.len() as u32, 0x004E_4942] {
        out.extend_from_slice(&word.to_le_bytes());
    }
    out.extend_from_slice(&bin);
    out
}

/// One triangle (glTF axes) under a node with `node` properties, no feature ids.
fn triangle_glb(node: Value, extras: Option<Value>) -> Vec<u8> {
    let positions: [[f32; 3]; 3] = [[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 2.0, 0.0]];
    let bin: Vec<u8> = positions
        .iter()
        .flatten()
        .flat_map(|c| c.to_le_bytes())
        .collect();
    let mut node = node;
    node["mesh"] = json!(0);
    let mut asset = json!({"version": "2.0"});
    if let Some(e) = extras {
        asset["extras"] = e;
    }
    glb_bytes(
        &json!({
            "asset": asset,
            "scene": 0,
            "scenes": [{"nodes": [0]}],
            "nodes": [node],
            "meshes": [{"primitives": [{"attributes": {"POSITION": 0}}]}],
            "accessors": [{"bufferView": 0, "componentType": 5126, "count": 3, "type": "VEC3",
                           "min": [0.0, 0.0, 0.0], "max": [1.0, 2.0, 0.0]}],
            "bufferViews": [{"buffer": 0, "byteLength": 36}],
            "buffers": [{"byteLength": 36}],
        }),
        bin,
    )
}

#[test]
fn bad_scene_files_are_errors_naming_the_file() {
    let dir = tempfile::tempdir().unwrap();
    let glb = dir.path().join("scene.glb");
    write_glb(&scene(), &glb).unwrap();
    let bytes = std::fs::read(&glb).unwrap();
    let truncated = dir.path().join("truncated.glb");
    std::fs::write(&truncated, &bytes[..bytes.len() / 2]).unwrap();
    assert_names(&read_glb(&truncated).unwrap_err(), &truncated);

    let no_ids = dir.path().join("no_ids.glb");
    std::fs::write(
        &no_ids,
        triangle_glb(
            json!({}),
            Some(json!({"crs": "EPSG:2154", "origin": [0.0, 0.0, 0.0]})),
        ),
    )
    .unwrap();
    let err = read_glb(&no_ids).unwrap_err();
    assert_names(&err, &no_ids);
    assert!(err.to_string().contains("_FEATURE_ID_0"), "{err}");

    let no_origin = dir.path().join("no_origin.glb");
    std::fs::write(&no_origin, triangle_glb(json!({}), None)).unwrap();
    assert!(read_glb(&no_origin)
        .unwrap_err()
        .to_string()
        .contains("extras"));

    let obj = dir.path().join("plain.obj");
    std::fs::write(&obj, "v 0 0 0\nv 1 0 0\nv 0 1 0\no object_1\nf 1 2 3\n").unwrap();
    let err = read_obj(&obj).unwrap_err();
    assert_names(&err, &obj);
    assert!(err.to_string().contains("sitecast scene"), "{err}");

    let ungrouped = dir.path().join("ungrouped.obj");
    std::fs::write(
        &ungrouped,
        "# sitecast scene: crs EPSG:2154 origin 1 2 3 (z up)\nv 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n",
    )
    .unwrap();
    let err = read_obj(&ungrouped).unwrap_err();
    assert_names(&err, &ungrouped);
    assert!(err.to_string().contains("object ids are missing"), "{err}");

    let missing = dir.path().join("missing.glb");
    assert_names(&load_scene(&missing).unwrap_err(), &missing);
    let other = dir.path().join("scene.ply");
    assert_names(&load_scene(&other).unwrap_err(), &other);
}

#[test]
fn failed_writes_leave_nothing_behind() {
    let dir = tempfile::tempdir().unwrap();
    let glb = dir.path().join("scene.glb");
    let obj = dir.path().join("scene.obj");
    write_glb(&scene(), &glb).unwrap();
    let before = std::fs::read(&glb).unwrap();
    // A triangle with the reserved id 0 is refused before anything is written.
    let mut broken = scene();
    broken.mesh.triangle_ids[0] = 0;
    assert!(write_glb(&broken, &glb).is_err());
    assert_eq!(std::fs::read(&glb).unwrap(), before);
    assert!(write_obj(&broken, &obj).is_err());
    assert!(!obj.exists());
    // A missing folder: an error naming it, no file.
    let nowhere = dir.path().join("missing").join("scene.glb");
    assert_names(&write_glb(&scene(), &nowhere).unwrap_err(), &nowhere);
    let names: Vec<_> = std::fs::read_dir(dir.path())
        .unwrap()
        .map(|e| e.unwrap().file_name())
        .collect();
    assert_eq!(names, vec![std::ffi::OsString::from("scene.glb")]);
}

#[test]
fn scene_json_has_counts_bounds_and_provenance() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("scene.json");
    let mut summary = SceneSummary::of_scene(&scene());
    summary.simplification.max_error_m = Some(0.5);
    summary.skipped.push(FeatureNote {
        feature_id: "BATIMENT0007".into(),
        reason: "no height".into(),
    });
    summary.command = "sitecast mesh ...".into();
    summary.inputs = vec!["dtm.tif".into()];
    summary.files = vec!["scene.glb".into()];
    summary
        .details
        .insert("terrain".into(), json!({"holes": 2}));
    write_scene_json(&path, &summary).unwrap();
    let v: Value = serde_json::from_str(&std::fs::read_to_string(&path).unwrap()).unwrap();
    assert_eq!(v["triangles"], 5);
    assert_eq!(v["vertices"], 9);
    assert_eq!(
        v["objects"],
        json!({"total": 3, "terrain": 1, "buildings": 1, "added": 1})
    );
    assert_eq!(v["origin"], json!(ORIGIN));
    assert_eq!(v["simplification"]["max_error_m"], 0.5);
    assert!(v["simplification"]["measured_max_error_m"].is_null());
    assert_eq!(v["skipped"][0]["feature_id"], "BATIMENT0007");
    assert_eq!(v["terrain"]["holes"], 2);
    let min_z = v["bounds"][0][2].as_f64().unwrap();
    assert!((min_z - (172.5 - 2.1)).abs() < 1e-5, "{min_z}");
    let max_y = v["bounds"][1][1].as_f64().unwrap();
    assert!((max_y - (6848000.456 + 1400.1)).abs() < 1e-3, "{max_y}");
}

#[test]
fn added_obj_is_placed_at_its_world_position() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("mast.obj");
    std::fs::write(
        &path,
        "# a mast\nv 0 0 0\nv 1 0 0\nv 0 0 30\nv 0 1 30\nf 1 2 3\nf 1 3 4\nf 1 1 2\n",
    )
    .unwrap();
    let frame = LocalFrame::at(Point3::from(ORIGIN));
    let at = [628100.0, 6848050.0, 170.0];
    let (mesh, info) = read_added_mesh(&path, at, &frame, 7).unwrap();
    // The degenerate face is dropped.
    assert_eq!(mesh.triangle_ids, vec![7, 7]);
    let expected = frame.to_local_f32(&Point3::new(628100.0, 6848050.0, 200.0));
    assert_eq!(mesh.positions[2], expected);
    assert_eq!(info.kind, ObjectKind::Added);
    assert_eq!((info.base_z, info.top_z), (Some(170.0), Some(200.0)));
    assert!(info.source.ends_with("mast.obj"));
    assert!(read_added_mesh(&path, at, &frame, 1).is_err());
}

#[test]
fn added_gltf_applies_node_transforms_and_turns_y_up_into_z_up() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("bridge.glb");
    // Translated by (1, 2, 3) in glTF axes: 1 east, 2 up, 3 south.
    std::fs::write(
        &path,
        triangle_glb(json!({"translation": [1.0, 2.0, 3.0]}), None),
    )
    .unwrap();
    let frame = LocalFrame::at(Point3::from(ORIGIN));
    let at = [628000.123, 6848000.456, 172.5];
    let (mesh, info) = read_added_mesh(&path, at, &frame, 4).unwrap();
    // glTF (0, 2, 0) + (1, 2, 3) = (1, 4, 3) → east 1, north −3, up 4.
    assert_eq!(mesh.positions[2], [1.0, -3.0, 4.0]);
    assert_eq!(mesh.positions[0], [1.0, -3.0, 2.0]);
    assert_eq!(info.top_z, Some(172.5 + 4.0));
    let bad = dir.path().join("bridge.stl");
    std::fs::write(&bad, "solid").unwrap();
    assert_names(&read_added_mesh(&bad, at, &frame, 4).unwrap_err(), &bad);
}

/// One triangle as glTF JSON, its buffer inline, with `primitive` as its only primitive.
fn inline_triangle_gltf(primitive: Value) -> String {
    json!({
        "asset": {"version": "2.0"},
        "scene": 0,
        "scenes": [{"nodes": [0]}],
        "nodes": [{"mesh": 0}],
        "meshes": [{"primitives": [primitive]}],
        "accessors": [
            {"bufferView": 0, "componentType": 5126, "count": 3, "type": "VEC3",
             "min": [0, 0, 0], "max": [1, 1, 0]},
            {"bufferView": 1, "componentType": 5126, "count": 1, "type": "SCALAR"}],
        "bufferViews": [{"buffer": 0, "byteLength": 36}, {"buffer": 0, "byteOffset": 36, "byteLength": 4}],
        "buffers": [{"byteLength": 40, "uri": "data:application/octet-stream;base64,\
AAAAAAAAAAAAAAAAAACAPwAAAAAAAAAAAAAAAAAAgD8AAAAAAAAAAA=="}],
    })
    .to_string()
}

/// Found by fuzzing: the gltf crate panicked (an index out of bounds in its validation) on a
/// primitive whose POSITION names an accessor the file does not have.
#[test]
fn issue15_a_gltf_naming_a_missing_accessor_is_an_error() {
    let dir = tempfile::tempdir().unwrap();
    let text = inline_triangle_gltf(json!({"attributes": {"POSITION": 9}}));
    let frame = LocalFrame::at(Point3::from(ORIGIN));
    for name in ["bridge.gltf", "scene.glb"] {
        let path = dir.path().join(name);
        std::fs::write(&path, &text).unwrap();
        let err = if name == "scene.glb" {
            read_glb(&path).unwrap_err()
        } else {
            read_added_mesh(&path, ORIGIN, &frame, 4).unwrap_err()
        };
        assert_names(&err, &path);
        assert!(
            err.to_string().contains("names accessor 9, the file has 2"),
            "{err}"
        );
    }
}

/// Found by fuzzing: the gltf crate's reader reached `unreachable!()` on float indices.
#[test]
fn issue15_a_gltf_with_float_indices_is_an_error() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("bridge.gltf");
    let text = inline_triangle_gltf(json!({"attributes": {"POSITION": 0}, "indices": 1}));
    std::fs::write(&path, text).unwrap();
    let frame = LocalFrame::at(Point3::from(ORIGIN));
    let err = read_added_mesh(&path, ORIGIN, &frame, 4).unwrap_err();
    assert_names(&err, &path);
    assert!(
        err.to_string()
            .contains("the indices are F32 Scalar, glTF requires unsigned scalars"),
        "{err}"
    );
}

/// Found by fuzzing: a glb declaring a length shorter than its own 12-byte header made the
/// gltf crate subtract with overflow (a panic in a debug build).
#[test]
fn issue15_a_glb_declaring_less_than_its_header_is_an_error() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("scene.glb");
    let mut bytes = b"glTF".to_vec();
    bytes.extend_from_slice(&2u32.to_le_bytes());
    bytes.extend_from_slice(&4u32.to_le_bytes());
    bytes.extend_from_slice(&[0; 20]);
    std::fs::write(&path, &bytes).unwrap();
    let err = read_glb(&path).unwrap_err();
    assert_names(&err, &path);
    assert!(
        err.to_string()
            .contains("the glb header declares 4 bytes, less than the header's own 12"),
        "{err}"
    );
}
