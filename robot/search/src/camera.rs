//! Camera geometry in the home frame: a pinhole camera's pose and
//! intrinsics ([`View`]: pixel to ray, point to pixel) and the frames a
//! camera with a range sensor delivers ([`Frame`]: RGB and depth). Real
//! cameras and the simulator's renderer (`homeseek-sim`) share them.

use crate::vec3::{cross, dot, sub, unit};

/// An RGB frame with its depth image.
#[derive(Debug, Clone, PartialEq)]
pub struct Frame {
    /// Width, px.
    pub width: u32,
    /// Height, px.
    pub height: u32,
    /// Row-major RGB, 3 bytes a pixel.
    pub rgb: Vec<u8>,
    /// Row-major range along each pixel's ray, metres.
    pub depth_m: Vec<f32>,
}

/// A pinhole camera's pose and intrinsics in the home frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct View {
    /// Optical centre, metres.
    pub eye_m: [f64; 3],
    forward: [f64; 3],
    right: [f64; 3],
    up: [f64; 3],
    focal_px: f64,
    /// Width, px.
    pub width: u32,
    /// Height, px.
    pub height: u32,
    /// Horizontal field of view, radians.
    pub hfov_rad: f64,
}

impl View {
    /// A camera at `eye_m` looking at `target_m` with a level horizon.
    pub fn looking_at(
        eye_m: [f64; 3],
        target_m: [f64; 3],
        hfov_rad: f64,
        width: u32,
        height: u32,
    ) -> Self {
        let forward = unit(sub(target_m, eye_m));
        let side = cross(forward, [0.0, 0.0, 1.0]);
        let right = if dot(side, side) < 1e-9 {
            [1.0, 0.0, 0.0]
        } else {
            unit(side)
        };
        let up = cross(right, forward);
        let hfov = hfov_rad.clamp(1e-3, 3.0);
        Self {
            eye_m,
            forward,
            right,
            up,
            focal_px: f64::from(width) / 2.0 / (hfov / 2.0).tan(),
            width,
            height,
            hfov_rad: hfov,
        }
    }

    /// The unit ray through pixel coordinates (`u`, `v`) (pixel centres at +0.5).
    pub fn ray(&self, u: f64, v: f64) -> [f64; 3] {
        let x = u - f64::from(self.width) / 2.0;
        let y = v - f64::from(self.height) / 2.0;
        unit([
            self.forward[0] * self.focal_px + self.right[0] * x - self.up[0] * y,
            self.forward[1] * self.focal_px + self.right[1] * x - self.up[1] * y,
            self.forward[2] * self.focal_px + self.right[2] * x - self.up[2] * y,
        ])
    }

    /// Where the point `p_m` falls in the image, if in front of the camera.
    pub fn project(&self, p_m: [f64; 3]) -> Option<(f64, f64)> {
        let rel = sub(p_m, self.eye_m);
        let z = dot(rel, self.forward);
        if z <= 1e-6 {
            return None;
        }
        Some((
            self.focal_px * dot(rel, self.right) / z + f64::from(self.width) / 2.0,
            -self.focal_px * dot(rel, self.up) / z + f64::from(self.height) / 2.0,
        ))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn projection_and_ray_agree() {
        let v = View::looking_at([0.5, 0.5, 2.0], [2.0, 2.0, 0.75], 1.0, 160, 120);
        let (u, w) = v.project([2.0, 2.0, 0.75]).unwrap();
        assert!((u - 80.0).abs() < 1e-6 && (w - 60.0).abs() < 1e-6);
        let p = [2.3, 1.7, 0.2];
        let (u, w) = v.project(p).unwrap();
        let r = v.ray(u, w);
        let to = unit(sub(p, v.eye_m));
        assert!(dot(r, to) > 1.0 - 1e-9);
    }
}
