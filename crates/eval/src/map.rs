//! A map over an image grid whose meaning its type says: [`Map<Depth>`] or
//! [`Map<InverseDepth>`], so a prediction's inverse depth cannot be taken for depth (or the
//! other way) by accident. [`DepthMap`] is the plain grid the protocols read.
//!
//! Convention: row-major, `data[r * width + c]` is pixel `(c, r)`; resizing is OpenCV's
//! bilinear ([`crate::resize::bilinear`], pixel centres, `align_corners = false`).

use std::marker::PhantomData;

use crate::DepthMap;

/// The meaning "depth" (metres, or one relative scale per image).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Depth {}

/// The meaning "inverse depth" (disparity up to scale).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum InverseDepth {}

/// `height x width` values meaning `M`: a [`DepthMap`] grid (read through `Deref`) with its
/// meaning in the type.
#[derive(Debug, Clone, PartialEq)]
pub struct Map<M> {
    grid: DepthMap,
    meaning: PhantomData<M>,
}

impl<M> std::ops::Deref for Map<M> {
    type Target = DepthMap;
    fn deref(&self) -> &DepthMap {
        &self.grid
    }
}

impl<M> Map<M> {
    /// A map of `data` (row-major).
    ///
    /// # Panics
    /// If `data` does not hold `height * width` values.
    pub fn new(height: usize, width: usize, data: Vec<f32>) -> Self {
        assert_eq!(
            data.len(),
            height * width,
            "a {height}x{width} map needs {} values",
            height * width
        );
        Self {
            grid: DepthMap {
                height,
                width,
                data,
            },
            meaning: PhantomData,
        }
    }

    /// The values as a plain grid (what the evaluation protocols read).
    pub fn into_grid(self) -> DepthMap {
        self.grid
    }

    /// Resized to `height x width`, OpenCV's bilinear rule.
    pub fn resized(&self, height: usize, width: usize) -> Self {
        Self {
            grid: crate::resize::bilinear(&self.grid, height, width),
            meaning: PhantomData,
        }
    }
}

impl Map<InverseDepth> {
    /// Depth `scale / inverse depth` at `height x width` (the inverse depth resized first, as
    /// the Eigen protocol resizes a disparity prediction).
    pub fn to_depth(&self, height: usize, width: usize, scale: f32) -> Map<Depth> {
        let up = crate::resize::bilinear(&self.grid, height, width);
        Map::new(height, width, up.data.iter().map(|d| scale / d).collect())
    }
}
