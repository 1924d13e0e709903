//! Run-length encoding of binary masks, as [`crate::msg::ClassMask::rle`] carries them.
//!
//! The format: pixels in row-major order (left to right, then top to bottom, as in
//! `sensor_msgs/Image`), grouped into runs of equal value. The counts alternate background,
//! foreground, background, ..., **starting with background**, so the first count is 0 when the
//! top-left pixel belongs to the object. Counts sum to `width * height`; a run longer than
//! `u32::MAX` is impossible at any image size we accept. An empty mask is `[width * height]`.
//! (COCO's RLE is the same idea in column-major order; ours follows the image memory layout so
//! decoding is a sequential fill.)

use crate::error::ValidationError;

/// Encodes a mask given as one byte per pixel (non-zero = object), row-major.
pub fn encode(mask: &[u8]) -> Vec<u32> {
    let mut counts = Vec::new();
    let mut current = false;
    let mut run: u32 = 0;
    for &px in mask {
        let fg = px != 0;
        if fg != current {
            counts.push(run);
            run = 0;
            current = fg;
        }
        run += 1;
    }
    counts.push(run);
    counts
}

/// Sum of the counts: the number of pixels the encoding covers.
pub fn pixel_count(counts: &[u32]) -> u64 {
    counts.iter().map(|&c| u64::from(c)).sum()
}

/// Number of object pixels.
pub fn area(counts: &[u32]) -> u64 {
    counts
        .iter()
        .skip(1)
        .step_by(2)
        .map(|&c| u64::from(c))
        .sum()
}

/// Checks that `counts` covers exactly `pixels` pixels.
pub fn check(counts: &[u32], pixels: u64) -> Result<(), ValidationError> {
    if counts.is_empty() {
        return Err(ValidationError::Invalid {
            field: "ClassMask.rle",
            reason: "empty (an empty mask is [width * height])",
        });
    }
    if pixel_count(counts) != pixels {
        return Err(ValidationError::Invalid {
            field: "ClassMask.rle",
            reason: "counts do not sum to width * height",
        });
    }
    Ok(())
}

/// Decodes into `out` (one byte per pixel: 1 = object, 0 = background), which must have exactly
/// as many pixels as the counts cover.
pub fn decode_into(counts: &[u32], out: &mut [u8]) -> Result<(), ValidationError> {
    check(counts, out.len() as u64)?;
    let mut pos = 0usize;
    for (i, &c) in counts.iter().enumerate() {
        let end = pos + c as usize;
        out[pos..end].fill(u8::from(i % 2 == 1));
        pos = end;
    }
    Ok(())
}

/// Decodes into a new buffer of `pixels` bytes.
pub fn decode(counts: &[u32], pixels: usize) -> Result<Vec<u8>, ValidationError> {
    let mut out = vec![0u8; pixels];
    decode_into(counts, &mut out)?;
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    #[test]
    fn known_encodings() {
        assert_eq!(encode(&[0, 0, 1, 1, 1, 0]), vec![2, 3, 1]);
        assert_eq!(encode(&[1, 1, 0]), vec![0, 2, 1]);
        assert_eq!(encode(&[0, 0, 0]), vec![3]);
        assert_eq!(encode(&[]), vec![0]);
        assert_eq!(area(&[2, 3, 1, 4]), 7);
    }

    #[test]
    fn wrong_sum_is_an_error() {
        let mut out = [0u8; 5];
        assert!(decode_into(&[2, 2], &mut out).is_err());
        assert!(decode_into(&[], &mut out).is_err());
        assert!(decode_into(&[u32::MAX, u32::MAX], &mut out).is_err());
    }

    proptest! {
        #[test]
        fn round_trip(mask in proptest::collection::vec(0u8..3, 0..400)) {
            let counts = encode(&mask);
            prop_assert_eq!(pixel_count(&counts), mask.len() as u64);
            let back = decode(&counts, mask.len()).unwrap();
            let binary: Vec<u8> = mask.iter().map(|&m| u8::from(m != 0)).collect();
            prop_assert_eq!(back, binary);
            prop_assert_eq!(area(&counts), mask.iter().filter(|&&m| m != 0).count() as u64);
        }
    }
}
