//! The terrain surface: a DTM as one triangulated surface — every sample at full resolution
//! near the camera, an error-bounded TIN beyond — with holes where the DTM has no data.
//!
//! # Algorithm
//! [`tin_from_grid`] (module [`tin`]) is greedy insertion in the spirit of Garland–Heckbert:
//! start from the two triangles of the grid's rectangle, repeatedly insert the sample with the
//! largest vertical error of the current triangulation, until every sample is within its
//! tolerance. It is written as a dedicated incremental Delaunay over the integer grid, as
//! delatin/pydelatin do (half-edges, each triangle rasterised over the grid to find its
//! worst sample, a priority queue of triangles, Lawson flips after each insertion, only the
//! touched triangles re-rasterised), not on spade: the work is dominated by rasterising
//! triangles against the grid, which spade does not do, and keeping candidates per triangle
//! needs the triangle-slot reuse of the dedicated structure. Exact integer predicates (the
//! vertices are grid samples) make it robust.
//!
//! # Guarantees (units: metres, grid cells)
//! * Every valid DTM sample covered by the mesh is within its allowed error `e` of the
//!   surface (vertical distance between the linear interpolation and the sample), measured
//!   over **all** samples ([`max_vertical_error`]).
//! * Within [`TerrainOptions::full_resolution_radius_m`] of the centre every valid sample is a
//!   vertex: the regular grid zone is part of the same Delaunay triangulation, so it joins
//!   the TIN without cracks or T-junctions.
//! * Nodata: a triangle that holds both valid and nodata samples is split (the most central
//!   sample first) until it is a lattice half-cell; then only triangles with three valid
//!   vertices are kept. No triangle has a nodata vertex or covers a nodata sample, and each
//!   hole is exactly the half-cells that touch nodata (heights are never zeroed). Cells
//!   beyond `radius_m` are treated the same way (the mesh ends on a staircase along the
//!   circle).
//! * View dependence: with [`ViewDependence`], the allowed error at a sample at distance `d`
//!   from the camera (3D, metres) is `e(d) = max(max_error_m, max_pixel_error · d / focal_px)`.
//!   A vertical error δ at distance d subtends at most δ/d radians (seen perpendicularly,
//!   the worst case), i.e. at most `focal_px · δ / d` pixels, so `δ ≤ max_pixel_error · d /
//!   focal_px` keeps it under `max_pixel_error` pixels anywhere in the image; `max_error_m`
//!   stays a floor so near terrain keeps its metric accuracy.
//! * Positions: cell centres in world f64 from the geotransform, shifted by the
//!   [`LocalFrame`] in f64, then narrowed to f32. Triangles carry [`TERRAIN_ID`] and are
//!   counter-clockwise seen from above (normals up).

pub mod tin;

use std::time::Instant;

use nalgebra::Point3;
use sitecast_geo::{Dtm, LocalFrame};

use crate::error::SceneError;
use crate::mesh::{Mesh, TERRAIN_ID};
pub use tin::{for_each_vertical_error, max_vertical_error, tin_from_grid, Tin};

/// View-dependent tolerance: the allowed error grows with the distance from the camera.
#[derive(Debug, Clone, PartialEq)]
pub struct ViewDependence {
    /// Camera centre in the local frame, metres.
    pub camera_local: [f64; 3],
    /// Focal length, pixels.
    pub focal_px: f64,
    /// Largest allowed vertical error seen in the image, pixels.
    pub max_pixel_error: f64,
}

/// What to mesh and how finely.
#[derive(Debug, Clone, PartialEq)]
pub struct TerrainOptions {
    /// Vertical error bound at every DTM sample, metres (> 0).
    pub max_error_m: f64,
    /// Every sample within this horizontal distance of `centre_local` is a vertex, metres.
    pub full_resolution_radius_m: f64,
    /// Centre of the meshed disc in the local frame (x, y), metres.
    pub centre_local: [f64; 2],
    /// Only cells whose centre lies within this horizontal distance of the centre are meshed.
    pub radius_m: f64,
    /// View-dependent tolerance, if any.
    pub view: Option<ViewDependence>,
}

/// What [`terrain_mesh`] made.
#[derive(Debug, Clone, PartialEq)]
pub struct TerrainReport {
    /// Triangles in the mesh.
    pub triangles: usize,
    /// Vertices in the mesh.
    pub vertices: usize,
    /// Measured largest vertical error over all covered samples, metres.
    pub max_error_m: f64,
    /// Nodata cells within the radius.
    pub nodata_cells: usize,
    /// Connected (8-neighbour) nodata regions within the radius, each left as a hole.
    pub holes: usize,
    /// Wall-clock time, seconds.
    pub seconds: f64,
}

fn invalid(reason: impl Into<String>) -> SceneError {
    SceneError::Terrain {
        reason: reason.into(),
    }
}

fn check_options(o: &TerrainOptions) -> Result<(), SceneError> {
    if !(o.max_error_m.is_finite() && o.max_error_m > 0.0) {
        return Err(invalid(format!(
            "max_error_m must be finite and > 0, got {}",
            o.max_error_m
        )));
    }
    if !(o.radius_m.is_finite() && o.radius_m > 0.0) {
        return Err(invalid(format!(
            "radius_m must be finite and > 0, got {}",
            o.radius_m
        )));
    }
    if !(o.full_resolution_radius_m.is_finite() && o.full_resolution_radius_m >= 0.0) {
        return Err(invalid(format!(
            "full_resolution_radius_m must be finite and >= 0, got {}",
            o.full_resolution_radius_m
        )));
    }
    if !o.centre_local.iter().all(|v| v.is_finite()) {
        return Err(invalid(format!(
            "centre_local must be finite, got {:?}",
            o.centre_local
        )));
    }
    if let Some(v) = &o.view {
        let good = v.camera_local.iter().all(|c| c.is_finite())
            && v.focal_px.is_finite()
            && v.focal_px > 0.0
            && v.max_pixel_error.is_finite()
            && v.max_pixel_error >= 0.0;
        if !good {
            return Err(invalid(format!(
                "view needs a finite camera, focal_px > 0 and max_pixel_error >= 0, got {v:?}"
            )));
        }
    }
    Ok(())
}

/// Meshes the DTM cells within `options.radius_m` of the centre as one terrain surface (see
/// the module doc for the guarantees). Errors on bad options, or when no valid cell lies
/// within the radius.
pub fn terrain_mesh(
    dtm: &Dtm,
    frame: &LocalFrame,
    options: &TerrainOptions,
) -> Result<(Mesh, TerrainReport), SceneError> {
    let start = Instant::now();
    check_options(options)?;
    let (w, h) = (dtm.width(), dtm.height());
    let all = dtm.heights();
    let local = |c: usize, r: usize| {
        let [x, y] = dtm.cell_centre(c, r);
        let z = all[r * w + c];
        frame.to_local(&Point3::new(x, y, if z.is_nan() { 0.0 } else { z as f64 }))
    };
    let [cx, cy] = options.centre_local;
    let dist2 = |c: usize, r: usize| {
        let l = local(c, r);
        (l.x - cx).powi(2) + (l.y - cy).powi(2)
    };
    let r2 = options.radius_m * options.radius_m;
    // Window of the cells within the radius.
    let (mut c0, mut c1, mut r0, mut r1) = (usize::MAX, 0, usize::MAX, 0);
    for r in 0..h {
        for c in 0..w {
            if dist2(c, r) <= r2 {
                (c0, c1, r0, r1) = (c0.min(c), c1.max(c), r0.min(r), r1.max(r));
            }
        }
    }
    if c0 > c1 {
        return Err(invalid(format!(
            "no DTM cell lies within {} m of the centre {:?} (local frame); check the centre and the DTM window",
            options.radius_m, options.centre_local
        )));
    }
    let (cw, ch) = (c1 - c0 + 1, r1 - r0 + 1);
    let full2 = options.full_resolution_radius_m.powi(2);
    let mut heights = vec![f32::NAN; cw * ch];
    let mut nodata = vec![false; cw * ch];
    let mut forced = vec![false; cw * ch];
    let mut tolerance = options.view.as_ref().map(|_| vec![0.0f32; cw * ch]);
    let mut valid = 0usize;
    for r in 0..ch {
        for c in 0..cw {
            let (dc, dr) = (c + c0, r + r0);
            let d2 = dist2(dc, dr);
            if d2 > r2 {
                continue;
            }
            let i = r * cw + c;
            let z = all[dr * w + dc];
            if z.is_nan() {
                nodata[i] = true;
                continue;
            }
            valid += 1;
            heights[i] = z;
            forced[i] = d2 <= full2;
            if let (Some(t), Some(v)) = (tolerance.as_mut(), options.view.as_ref()) {
                let l = local(dc, dr);
                let p = v.camera_local;
                let d = ((l.x - p[0]).powi(2) + (l.y - p[1]).powi(2) + (l.z - p[2]).powi(2)).sqrt();
                t[i] = options.max_error_m.max(v.max_pixel_error * d / v.focal_px) as f32;
            }
        }
    }
    let nodata_cells = nodata.iter().filter(|&&n| n).count();
    if valid == 0 {
        return Err(invalid(format!(
            "all {nodata_cells} DTM cells within {} m of the centre are nodata; the site may be in a hole of the DTM",
            options.radius_m
        )));
    }
    let tin = tin::build(
        &heights,
        cw,
        ch,
        &tin::Constraints {
            max_error: options.max_error_m,
            tolerance: tolerance.as_deref(),
            forced: Some(&forced),
        },
    );
    if tin.triangles.is_empty() {
        return Err(invalid(format!(
            "the {valid} valid DTM cells within {} m of the centre form no triangle (a mesh needs 2x2 adjacent valid cells)",
            options.radius_m
        )));
    }
    let max_error_m = max_vertical_error(&heights, cw, &tin);
    let mesh = Mesh {
        positions: tin
            .vertices
            .iter()
            .map(|&[c, r]| {
                let (c, r) = (c as usize + c0, r as usize + r0);
                let [x, y] = dtm.cell_centre(c, r);
                frame.to_local_f32(&Point3::new(x, y, all[r * w + c] as f64))
            })
            .collect(),
        triangle_ids: vec![TERRAIN_ID; tin.triangles.len()],
        triangles: tin.triangles,
    };
    let report = TerrainReport {
        triangles: mesh.triangles.len(),
        vertices: mesh.positions.len(),
        max_error_m,
        nodata_cells,
        holes: count_regions(&nodata, cw, ch),
        seconds: start.elapsed().as_secs_f64(),
    };
    tracing::debug!(?report, "terrain mesh");
    Ok((mesh, report))
}

/// Number of 8-connected regions of `true` cells.
fn count_regions(mask: &[bool], w: usize, h: usize) -> usize {
    let mut seen = vec![false; mask.len()];
    let mut stack = Vec::new();
    let mut regions = 0;
    for start in 0..mask.len() {
        if !mask[start] || seen[start] {
            continue;
        }
        regions += 1;
        seen[start] = true;
        stack.push(start);
        while let Some(i) = stack.pop() {
            let (x, y) = ((i % w) as i64, (i / w) as i64);
            for (dx, dy) in [
                (-1, -1),
                (0, -1),
                (1, -1),
                (-1, 0),
                (1, 0),
                (-1, 1),
                (0, 1),
                (1, 1),
            ] {
                let (nx, ny) = (x + dx, y + dy);
                if nx < 0 || ny < 0 || nx >= w as i64 || ny >= h as i64 {
                    continue;
                }
                let j = ny as usize * w + nx as usize;
                if mask[j] && !seen[j] {
                    seen[j] = true;
                    stack.push(j);
                }
            }
        }
    }
    regions
}

#[cfg(test)]
mod tests;
