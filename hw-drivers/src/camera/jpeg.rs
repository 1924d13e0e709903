//! JPEG: encoding rgb8 frames for topics that leave the machine and for recordings
//! (`jpeg-encoder`), decoding MJPEG frames from UVC cameras (`zune-jpeg`).

use super::error::CameraError;

/// Encodes `rgb` (`width * height * 3` bytes) as a baseline JPEG of `quality` (1..=100).
pub fn encode_rgb(
    rgb: &[u8],
    width: u32,
    height: u32,
    quality: u8,
) -> Result<Vec<u8>, CameraError> {
    let (w, h) = (
        u16::try_from(width).map_err(|_| CameraError::Jpeg(format!("width {width} > 65535")))?,
        u16::try_from(height).map_err(|_| CameraError::Jpeg(format!("height {height} > 65535")))?,
    );
    if rgb.len() != usize::from(w) * usize::from(h) * 3 {
        return Err(CameraError::BadFrame(format!(
            "{width}x{height} rgb8 with {} bytes",
            rgb.len()
        )));
    }
    let mut out = Vec::with_capacity(rgb.len() / 8);
    let encoder = jpeg_encoder::Encoder::new(&mut out, quality.clamp(1, 100));
    encoder
        .encode(rgb, w, h, jpeg_encoder::ColorType::Rgb)
        .map_err(|e| CameraError::Jpeg(e.to_string()))?;
    Ok(out)
}

/// Decodes a JPEG (an MJPEG frame) to rgb8; returns (width, height, pixels).
pub fn decode_rgb(jpeg: &[u8]) -> Result<(u32, u32, Vec<u8>), CameraError> {
    let img = vca_protocol::jpeg::decode_rgb8(jpeg).map_err(|e| CameraError::Jpeg(e.0))?;
    Ok((img.width as u32, img.height as u32, img.data))
}
