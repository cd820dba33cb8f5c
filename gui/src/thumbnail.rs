//! Decoding the 8-bit display copies of images (`Thumbnail`: JPEG or PNG8) into grey pixels.
//! Hostile data gives an error, never a panic: sizes are checked against the message before
//! any buffer is allocated, and the decoders run under `catch_unwind` as a last guard.

use crate::proto::{self, ImageEncoding};

/// Images larger than this (either side) are refused undecoded.
pub const MAX_SIDE_PX: u32 = 4096;

/// A decoded 8-bit grey image, row-major.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Gray {
    pub width: usize,
    pub height: usize,
    pub pixels: Vec<u8>,
}

/// The thumbnail's pixels, checked against its stated size.
pub fn decode(t: &proto::Thumbnail) -> Result<Gray, String> {
    let (w, h) = (t.width_px, t.height_px);
    if w == 0 || h == 0 || w > MAX_SIDE_PX || h > MAX_SIDE_PX {
        return Err(format!("thumbnail size {w} x {h} px is empty or too large"));
    }
    let img = match ImageEncoding::try_from(t.encoding) {
        Ok(ImageEncoding::Jpeg) => guarded(|| jpeg(&t.data))?,
        Ok(ImageEncoding::Png8) => guarded(|| png8(&t.data))?,
        _ => return Err(format!("thumbnail encoding {} is not JPEG or PNG8", t.encoding)),
    };
    if (img.width, img.height) != (w as usize, h as usize) {
        return Err(format!(
            "thumbnail decodes to {} x {} px, the message says {w} x {h}",
            img.width, img.height
        ));
    }
    Ok(img)
}

fn guarded(f: impl FnOnce() -> Result<Gray, String>) -> Result<Gray, String> {
    std::panic::catch_unwind(std::panic::AssertUnwindSafe(f))
        .unwrap_or_else(|_| Err("the image decoder failed on this data".to_owned()))
}

fn jpeg(data: &[u8]) -> Result<Gray, String> {
    use zune_jpeg::zune_core::{bytestream::ZCursor, colorspace::ColorSpace, options::DecoderOptions};
    let opts = DecoderOptions::default()
        .jpeg_set_out_colorspace(ColorSpace::Luma)
        .set_max_width(MAX_SIDE_PX as usize)
        .set_max_height(MAX_SIDE_PX as usize);
    let mut dec = zune_jpeg::JpegDecoder::new_with_options(ZCursor::new(data), opts);
    let pixels = dec.decode().map_err(|e| format!("JPEG: {e:?}"))?;
    let (width, height) = dec.dimensions().ok_or("JPEG: no size")?;
    if pixels.len() != width * height {
        return Err(format!("JPEG: {} bytes for {width} x {height} grey pixels", pixels.len()));
    }
    Ok(Gray { width, height, pixels })
}

fn png8(data: &[u8]) -> Result<Gray, String> {
    let mut dec = png::Decoder::new(std::io::Cursor::new(data));
    dec.set_transformations(png::Transformations::EXPAND);
    let mut reader = dec.read_info().map_err(|e| format!("PNG: {e}"))?;
    let info = reader.info();
    let (w, h) = (info.width, info.height);
    if w == 0 || h == 0 || w > MAX_SIDE_PX || h > MAX_SIDE_PX {
        return Err(format!("PNG: size {w} x {h} px"));
    }
    let size = reader.output_buffer_size().ok_or("PNG: size overflows")?;
    let mut buf = vec![0u8; size];
    let frame = reader.next_frame(&mut buf).map_err(|e| format!("PNG: {e}"))?;
    if frame.bit_depth != png::BitDepth::Eight {
        return Err(format!("PNG: {:?}-bit, not 8-bit", frame.bit_depth));
    }
    let (width, height) = (frame.width as usize, frame.height as usize);
    let channels = frame.color_type.samples();
    let line = frame.line_size;
    let mut pixels = Vec::with_capacity(width * height);
    for row in buf.chunks(line).take(height) {
        // Grey PNG8 is one channel; for anything else take the first (red or grey) channel.
        pixels.extend(row.iter().step_by(channels).take(width));
    }
    if pixels.len() != width * height {
        return Err("PNG: short image".to_owned());
    }
    Ok(Gray { width, height, pixels })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn garbage_is_an_error() {
        for enc in [ImageEncoding::Jpeg, ImageEncoding::Png8, ImageEncoding::Png16] {
            let t = proto::Thumbnail {
                encoding: enc as i32,
                data: vec![0xff, 0xd8, 1, 2, 3],
                width_px: 2,
                height_px: 2,
            };
            assert!(decode(&t).is_err());
        }
        let t = proto::Thumbnail {
            encoding: ImageEncoding::Jpeg as i32,
            data: vec![],
            width_px: 100_000,
            height_px: 2,
        };
        assert!(decode(&t).is_err());
    }
}
