//! Stored frames: PNG for export (lossless, so images and masks come back bit-exact), PNG or
//! JPEG on import (LeRobot's image writer stores PNG; other writers may store JPEG).

use std::io::Cursor;

use crate::dataset::Hwc;

/// Encodes an H x W x C image (C = 1 grey, 3 RGB) as an 8-bit PNG (fast deflate).
pub fn encode_png(img: &Hwc) -> Result<Vec<u8>, String> {
    let color = match img.channels {
        1 => png::ColorType::Grayscale,
        3 => png::ColorType::Rgb,
        c => return Err(format!("{c} channels (1 or 3)")),
    };
    let mut out = Vec::with_capacity(img.data.len() / 2 + 128);
    let mut enc = png::Encoder::new(&mut out, img.width as u32, img.height as u32);
    enc.set_color(color);
    enc.set_depth(png::BitDepth::Eight);
    enc.set_compression(png::Compression::Fast);
    let mut w = enc.write_header().map_err(|e| e.to_string())?;
    w.write_image_data(&img.data).map_err(|e| e.to_string())?;
    w.finish().map_err(|e| e.to_string())?;
    Ok(out)
}

/// Decodes a PNG or JPEG (by its signature) to H x W x `channels` (1: grey, 3: RGB), 8 bits:
/// grey becomes RGB by repetition, RGB becomes grey by taking its first channel, alpha is
/// dropped, 16-bit samples keep their high byte.
pub fn decode(bytes: &[u8], channels: usize) -> Result<Hwc, String> {
    let img = if bytes.starts_with(b"\x89PNG\r\n\x1a\n") {
        decode_png(bytes)?
    } else if bytes.starts_with(&[0xFF, 0xD8]) {
        crate::dataset::decode_jpeg(bytes)?
    } else {
        return Err("neither PNG nor JPEG".into());
    };
    convert(img, channels)
}

fn decode_png(bytes: &[u8]) -> Result<Hwc, String> {
    let mut dec = png::Decoder::new(Cursor::new(bytes));
    dec.set_transformations(png::Transformations::EXPAND | png::Transformations::STRIP_16);
    let mut reader = dec.read_info().map_err(|e| format!("png: {e}"))?;
    let size = reader
        .output_buffer_size()
        .ok_or("png: image too large for memory")?;
    let mut buf = vec![0u8; size];
    let info = reader
        .next_frame(&mut buf)
        .map_err(|e| format!("png: {e}"))?;
    let channels = info.color_type.samples();
    let (w, h) = (info.width as usize, info.height as usize);
    let mut data = Vec::with_capacity(w * h * channels);
    for row in buf.chunks(info.line_size).take(h) {
        data.extend_from_slice(&row[..w * channels]);
    }
    Ok(Hwc {
        height: h,
        width: w,
        channels,
        data,
    })
}

/// Grey, grey+alpha, RGB or RGBA to `channels` (1 or 3).
fn convert(img: Hwc, channels: usize) -> Result<Hwc, String> {
    if img.channels == channels {
        return Ok(img);
    }
    let data: Vec<u8> = match (img.channels, channels) {
        (1 | 2, 3) => img
            .data
            .chunks_exact(img.channels)
            .flat_map(|p| [p[0], p[0], p[0]])
            .collect(),
        (3 | 4, 3) | (2..=4, 1) => img
            .data
            .chunks_exact(img.channels)
            .flat_map(|p| p[..channels].to_vec())
            .collect(),
        (from, to) => return Err(format!("{from} channels cannot become {to}")),
    };
    Ok(Hwc {
        channels,
        data,
        ..img
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn png_round_trips_exactly() {
        for channels in [1, 3] {
            let img = Hwc {
                height: 5,
                width: 7,
                channels,
                data: (0..5 * 7 * channels)
                    .map(|i| (i * 37 % 256) as u8)
                    .collect(),
            };
            let png = encode_png(&img).unwrap();
            assert_eq!(decode(&png, channels).unwrap(), img);
        }
        let grey = Hwc {
            height: 1,
            width: 2,
            channels: 1,
            data: vec![3, 200],
        };
        let rgb = decode(&encode_png(&grey).unwrap(), 3).unwrap();
        assert_eq!(rgb.data, [3, 3, 3, 200, 200, 200]);
        assert!(decode(b"GIF89a", 3).is_err());
    }
}
