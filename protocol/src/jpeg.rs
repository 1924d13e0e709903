//! The project's one JPEG decoder (`zune-jpeg`), for the payloads of
//! [`CompressedImage`](crate::msg::CompressedImage) and of recorded or downloaded datasets:
//! behind the `jpeg` feature, which the recorder, the ml-worker and the camera drivers enable
//! (rt-core does not).

/// A JPEG that could not be decoded.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("jpeg: {0}")]
pub struct JpegError(pub String);

/// A decoded image: `height` rows of `width` RGB pixels, row-major, 3 bytes per pixel.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Rgb8 {
    /// Columns, pixels.
    pub width: usize,
    /// Rows, pixels.
    pub height: usize,
    /// `height * width * 3` bytes.
    pub data: Vec<u8>,
}

/// Decodes `jpeg` to rgb8 (grey and CMYK JPEGs are converted to RGB).
pub fn decode_rgb8(jpeg: &[u8]) -> Result<Rgb8, JpegError> {
    use zune_jpeg::zune_core::colorspace::ColorSpace;
    use zune_jpeg::zune_core::options::DecoderOptions;
    let options = DecoderOptions::default().jpeg_set_out_colorspace(ColorSpace::RGB);
    let mut decoder = zune_jpeg::JpegDecoder::new_with_options(jpeg, options);
    let data = decoder.decode().map_err(|e| JpegError(format!("{e:?}")))?;
    let (width, height) = decoder
        .dimensions()
        .ok_or_else(|| JpegError("no dimensions after decoding".into()))?;
    if data.len() != width * height * 3 {
        return Err(JpegError(format!(
            "{} bytes decoded for {width}x{height} RGB",
            data.len()
        )));
    }
    Ok(Rgb8 {
        width,
        height,
        data,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn what_is_not_a_jpeg_is_an_error() {
        assert!(decode_rgb8(b"not a jpeg").is_err());
        assert!(decode_rgb8(&[]).is_err());
    }
}
