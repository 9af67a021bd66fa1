//! The written site, read back through sitecast-geo and sitecast-camera, agrees with the
//! generator's ground truth.

use nalgebra::Point3;
use sitecast_camera::CameraFile;
use sitecast_geo::{read_footprints, AttrValue, Crs, Dtm, DtmReadOptions};
use sitecast_synth::{Quirk, Site, SiteSize, SiteSpec, NODATA, SITE_CENTRE};

fn written_site() -> (Site, tempfile::TempDir) {
    let site = Site::generate(SiteSpec {
        seed: 5,
        size: SiteSize::Small,
    })
    .unwrap();
    let dir = tempfile::tempdir().unwrap();
    site.write(dir.path(), "test").unwrap();
    (site, dir)
}

#[test]
fn dtm_holds_the_analytic_terrain_and_its_holes() {
    let (site, dir) = written_site();
    let dtm = Dtm::read_all(&dir.path().join("dtm.tif"), &DtmReadOptions::default()).unwrap();
    assert_eq!((dtm.width(), dtm.height()), (800, 800));
    assert_eq!(dtm.crs().authority_code().as_deref(), Some("EPSG:2154"));
    let mut holes = 0;
    for row in (0..800).step_by(7) {
        for col in (0..800).step_by(7) {
            let [x, y] = dtm.cell_centre(col, row);
            let (east, north) = (x - SITE_CENTRE[0], y - SITE_CENTRE[1]);
            match dtm.height_at_cell(col, row) {
                None => {
                    assert!(
                        site.terrain.is_hole(east, north),
                        "unexpected nodata at {x},{y}"
                    );
                    holes += 1;
                }
                Some(h) => {
                    let truth = site.terrain.height(east, north);
                    // f32 storage of ~160 m heights: half an ulp is 7.6e-6 m.
                    assert!((h as f64 - truth).abs() < 1e-5, "{h} vs {truth} at {x},{y}");
                }
            }
        }
    }
    assert!(holes > 0, "the sampled grid should cross a nodata hole");
    let (_, _, _, grid) = site.dtm_grid();
    let expected = grid.iter().filter(|&&h| h == NODATA as f32).count();
    assert_eq!(dtm.nodata_count(), expected);
}

#[test]
fn footprints_carry_gutter_altitudes_and_bd_topo_attributes() {
    let (site, dir) = written_site();
    let crs = Crs::from_user_input("EPSG:2154").unwrap();
    let set = read_footprints(&dir.path().join("buildings.gpkg"), None, None, &crs).unwrap();
    assert!(set.skipped.is_empty(), "{:?}", set.skipped);
    assert_eq!(set.features.len(), site.buildings.len());
    for (feature, plan) in set.features.iter().zip(&site.buildings) {
        assert_eq!(
            feature.attribute("ID").and_then(AttrValue::as_str),
            Some(plan.id.as_str())
        );
        let ground = site.ground_min_z(plan);
        let gutter = ground + plan.height_m;
        for polygon in &feature.polygons {
            for v in polygon
                .exterior
                .iter()
                .chain(polygon.holes.iter().flatten())
            {
                assert!(
                    (v[2] - gutter).abs() < 1e-9,
                    "{}: z {} vs {gutter}",
                    plan.id,
                    v[2]
                );
            }
        }
        let height = feature.attribute("HAUTEUR").unwrap();
        if plan.quirks.contains(&Quirk::MissingHeightAttribute) {
            assert_eq!(height, &AttrValue::Null);
        } else {
            assert_eq!(height.as_f64(), Some(plan.height_m));
        }
        let z_min_sol = feature
            .attribute("Z_MIN_SOL")
            .and_then(AttrValue::as_f64)
            .unwrap();
        assert!((z_min_sol - ground).abs() < 1e-9);
        assert_eq!(feature.polygons.len(), plan.polygons.len());
        assert_eq!(
            feature.polygons[0].holes.len(),
            plan.polygons[0].holes.len()
        );
    }
}

#[test]
fn camera_stands_on_its_mast_and_sees_the_named_buildings() {
    let (site, dir) = written_site();
    let camera = CameraFile::read_json(&dir.path().join("camera.json")).unwrap();
    let pose = &camera.pose.as_ref().unwrap().pose;
    assert!((pose.centre().z - site.terrain.height(0.0, 0.0) - 12.0).abs() < 1e-9);
    // Every named building but the shed at the edge of the view projects into the image.
    let mut seen = 0;
    for plan in site
        .buildings
        .iter()
        .filter(|b| b.distance_m() > 30.0)
        .take(8)
    {
        let v = plan.vertices().next().unwrap();
        let p = Point3::new(
            SITE_CENTRE[0] + v[0],
            SITE_CENTRE[1] + v[1],
            site.ground_min_z(plan) + plan.height_m,
        );
        if let Some(px) = camera.model.project(&pose.world_to_camera(&p)) {
            seen += camera.model.contains_pixel(&px) as usize;
        }
    }
    assert!(seen >= 7, "only {seen} of the named buildings are in view");
}
