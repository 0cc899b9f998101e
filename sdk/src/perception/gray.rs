//! RGB → gray with OpenCV's weights and rounding.
//!
//! OpenCV's 8-bit `cvtColor(RGB2GRAY)` is fixed point: 0.299, 0.587 and 0.114
//! scaled by 2¹⁵ (9798, 19235, 3735, summing to 2¹⁵), rounded half up.
//! Matching it bit for bit keeps the flow identical to the reference
//! pipeline's (a test checks every one of the 2²⁴ colours against OpenCV).

const R_WEIGHT: u32 = 9798;
const G_WEIGHT: u32 = 19235;
const B_WEIGHT: u32 = 3735;
const SHIFT: u32 = 15;

/// Converts packed RGB bytes to gray, one byte a pixel. `gray` must hold
/// `rgb.len() / 3` bytes.
pub fn rgb_to_gray(rgb: &[u8], gray: &mut [u8]) {
    for (g, p) in gray.iter_mut().zip(rgb.chunks_exact(3)) {
        let y =
            u32::from(p[0]) * R_WEIGHT + u32::from(p[1]) * G_WEIGHT + u32::from(p[2]) * B_WEIGHT;
        *g = ((y + (1 << (SHIFT - 1))) >> SHIFT) as u8;
    }
}
