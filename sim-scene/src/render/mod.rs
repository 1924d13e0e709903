//! CPU rendering: [`mesh`] (world-space triangles, primitive shapes), [`camera`] (pinhole
//! optics) and [`raster`] (the z-buffered rasteriser writing RGB and instance ids together).

pub mod camera;
pub mod mesh;
pub mod raster;

pub use camera::PinholeCamera;
pub use mesh::{DrawList, NO_INSTANCE, Paint, Rgb, TableTexture, Triangle};
pub use raster::{Frame, render};

/// A render size `WIDTHxHEIGHT` (pixels, both positive) from a command line, e.g. `64x48`: the
/// `--resolution` of vca-sim-scene, `vca demo` and vca-ml-eval.
pub fn parse_size(s: &str) -> Result<(u32, u32), String> {
    let (w, h) = s
        .split_once('x')
        .ok_or("expected WIDTHxHEIGHT, e.g. 64x48")?;
    let w: u32 = w.parse().map_err(|_| format!("bad width {w:?}"))?;
    let h: u32 = h.parse().map_err(|_| format!("bad height {h:?}"))?;
    if w == 0 || h == 0 {
        return Err("sizes must be positive".into());
    }
    Ok((w, h))
}

#[cfg(test)]
mod tests {
    #[test]
    fn sizes_parse_and_bad_ones_say_why() {
        assert_eq!(super::parse_size("64x48"), Ok((64, 48)));
        assert!(
            super::parse_size("64")
                .unwrap_err()
                .contains("WIDTHxHEIGHT")
        );
        assert!(super::parse_size("ax48").unwrap_err().contains("width"));
        assert!(super::parse_size("64x0").unwrap_err().contains("positive"));
    }
}
