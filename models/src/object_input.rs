//! The host-side inputs of the RGB-D object-pose runners (`densefusion`, `dttdnet`), as
//! DenseFusion's LINEMOD loader builds them (j96w/DenseFusion `datasets/linemod/dataset.py`:
//! `get_bbox`, the `choose` sampling, the back-projection, the normalisation): a crop whose
//! sides are multiples of 40, `choose` from the mask inside it, the points from the depth.
//!
//! Where we differ, and why:
//! - `get_bbox` hard-codes a 480 × 640 image and borders up to 680; [`crop_box`] takes the
//!   image size and continues the borders in steps of 40 (identical on 480 × 640). A crop
//!   larger than the image (only possible for sizes other than 480 × 640) is clamped at 0,
//!   where the original would slice with a negative start.
//! - The original subsamples the mask pixels with `np.random.shuffle`; [`sample_choose`] keeps
//!   the N pixels of smallest [`pcg_hash`]`(seed ^ index)`, in increasing index order as the
//!   original keeps them (DTTDNet's filter depends on the point order: sorted either way).
//!   Fewer mask pixels than N are wrap-padded (`np.pad(…, 'wrap')`), as there.
//!
//! DTTDNet's loader (augcog/DTTD2 `dataset/dttd_iphone/dataset.py`) differs in three places:
//! its box is the mask's own (`rmax + 1`, no clamp of the far edge to the last row), its
//! borders run to 1920 (the same rounding up to 40 otherwise), and it samples **with**
//! replacement (`np.random.choice`, then sorted; an empty mask is zero-padded). Passing the
//! mask's exclusive box to [`crop_box`] gives its crop except where the mask touches the last
//! row or column; [`sample_choose`] never repeats a pixel. Either way the points stay in
//! increasing index order, which DTTDNet's filter expects.

use posefuse_engine::pcg_hash;

use crate::ModelError;

const NAME: &str = "object input";
/// The crop sides' step (`border_list`).
const STEP: i64 = 40;

/// A crop `rows rmin..rmax`, `columns cmin..cmax` of the image.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct CropBox {
    /// First row.
    pub rmin: usize,
    /// One past the last row.
    pub rmax: usize,
    /// First column.
    pub cmin: usize,
    /// One past the last column.
    pub cmax: usize,
}

impl CropBox {
    /// `(height, width)` of the crop.
    pub fn size(&self) -> (usize, usize) {
        (self.rmax - self.rmin, self.cmax - self.cmin)
    }
}

/// `get_bbox([x, y, w, h])` for an image of `height × width`: the box clamped into the
/// image (its far edge to the last row / column), each side rounded up to the next multiple
/// of 40 (a side already a positive multiple stays; 0 becomes 40), centred on the box's
/// integer centre, shifted back inside the image.
///
/// # Errors
/// [`ModelError::Input`] on `box` for a negative width or height, a box that misses the
/// image, or an empty image.
pub fn crop_box(bbox: [i64; 4], height: usize, width: usize) -> Result<CropBox, ModelError> {
    let (h, w) = (height as i64, width as i64);
    let misses = bbox[0] >= w || bbox[1] >= h || bbox[0] + bbox[2] < 0 || bbox[1] + bbox[3] < 0;
    if bbox[2] < 0 || bbox[3] < 0 || h == 0 || w == 0 || misses {
        return Err(ModelError::input(
            NAME,
            "box",
            format!("[x, y, w ≥ 0, h ≥ 0] overlapping the {height} × {width} image"),
            format!("{bbox:?}"),
        ));
    }
    let (h, w) = (height as i64, width as i64);
    let rmin = bbox[1].max(0);
    let rmax = (bbox[1] + bbox[3]).min(h - 1);
    let cmin = bbox[0].max(0);
    let cmax = (bbox[0] + bbox[2]).min(w - 1);
    // border_list = [-1, 40, 80, …]: the first border above the side, unless it sits on one.
    let round = |side: i64| {
        if side % STEP != 0 || side == 0 {
            (side / STEP + 1) * STEP
        } else {
            side
        }
    };
    let (rb, cb) = (round(rmax - rmin), round(cmax - cmin));
    // Python's int() of a positive half truncates; the sum is ≥ 0 after the clamps.
    let (rc, cc) = ((rmin + rmax) / 2, (cmin + cmax) / 2);
    let place = |centre: i64, side: i64, limit: i64| {
        let (mut lo, mut hi) = (centre - side / 2, centre + side / 2);
        if lo < 0 {
            hi -= lo;
            lo = 0;
        }
        if hi > limit {
            lo -= hi - limit;
            hi = limit;
        }
        (lo.max(0) as usize, hi.max(0) as usize)
    };
    let (rmin, rmax) = place(rc, rb, h);
    let (cmin, cmax) = place(cc, cb, w);
    Ok(CropBox { rmin, rmax, cmin, cmax })
}

/// `choose`: `num` row-major indices into the crop of the pixels where `mask_crop` is set
/// (see the module docs for the subsampling and the wrap padding).
///
/// # Errors
/// [`ModelError::Input`] on `mask` when no pixel is set (the original returns an empty sample
/// and the evaluation counts a lost detection), or `num` is 0.
pub fn sample_choose(mask_crop: &[bool], num: usize, seed: u32) -> Result<Vec<i32>, ModelError> {
    let pixels: Vec<usize> = (0..mask_crop.len()).filter(|&i| mask_crop[i]).collect();
    if pixels.is_empty() || num == 0 {
        return Err(ModelError::input(
            NAME,
            "mask",
            "at least one mask pixel with depth in the crop, and N ≥ 1 points",
            format!("{} pixels, N = {num}", pixels.len()),
        ));
    }
    let picked: Vec<usize> = if pixels.len() > num {
        let mut keyed: Vec<(u32, usize)> = pixels.iter().map(|&i| (pcg_hash(seed ^ i as u32), i)).collect();
        keyed.select_nth_unstable(num - 1);
        let mut kept: Vec<usize> = keyed[..num].iter().map(|&(_, i)| i).collect();
        kept.sort_unstable();
        kept
    } else {
        (0..num).map(|k| pixels[k % pixels.len()]).collect()
    };
    Ok(picked.into_iter().map(|i| i as i32).collect())
}

/// The points of `choose` in metres: `z = depth / scale`, `x = (u − cx) z / fx`,
/// `y = (v − cy) z / fy` at column u and row v of the full image, in f32 in the original's
/// order (`[(u − cx)·d/fx, (v − cy)·d/fy, d] / scale`). `depth` is the full `width`-wide
/// image; `intrinsics` are fx, fy, cx, cy.
///
/// # Shapes
/// `choose (N)` → `(N, 3)` flattened.
pub fn back_project(
    depth: &[f32],
    width: usize,
    crop: &CropBox,
    choose: &[i32],
    intrinsics: [f32; 4],
    scale: f32,
) -> Vec<f32> {
    let [fx, fy, cx, cy] = intrinsics;
    let cw = crop.cmax - crop.cmin;
    choose
        .iter()
        .flat_map(|&i| {
            let (v, u) = (crop.rmin + i as usize / cw, crop.cmin + i as usize % cw);
            let d = depth[v * width + u];
            [
                (u as f32 - cx) * d / fx / scale,
                (v as f32 - cy) * d / fy / scale,
                d / scale,
            ]
        })
        .collect()
}

/// `image_crop (3, h, w)` from an RGB image `(H, W, 3)` u8: the crop, channel-first,
/// `(x − mean) / std` with ImageNet's mean and std applied to the 0–255 values (both repos'
/// datasets do; the networks were trained on it).
pub fn normalize_crop(rgb: &[u8], width: usize, crop: &CropBox) -> Vec<f32> {
    let (h, w) = crop.size();
    let mut out = vec![0f32; 3 * h * w];
    for c in 0..3 {
        let (mean, std) = (crate::IMAGENET_MEAN[c], crate::IMAGENET_STD[c]);
        for y in 0..h {
            for x in 0..w {
                let v = rgb[((crop.rmin + y) * width + crop.cmin + x) * 3 + c] as f32;
                out[(c * h + y) * w + x] = (v - mean) / std;
            }
        }
    }
    out
}
