//! PNG writers, so end-to-end tests can put synthetic paintings in real files.

use std::fs::File;
use std::io::{self, BufWriter};
use std::path::Path;

fn check(
    width: usize,
    height: usize,
    samples: usize,
    len: usize,
    what: &str,
) -> io::Result<(u32, u32)> {
    if width == 0 || height == 0 || width * height * samples != len {
        return Err(io::Error::new(
            io::ErrorKind::InvalidInput,
            format!("{what} has {len} samples, expected {width} × {height} × {samples} (non-zero)"),
        ));
    }
    let w = u32::try_from(width).map_err(|e| io::Error::new(io::ErrorKind::InvalidInput, e))?;
    let h = u32::try_from(height).map_err(|e| io::Error::new(io::ErrorKind::InvalidInput, e))?;
    Ok((w, h))
}

fn write(
    path: &Path,
    w: u32,
    h: u32,
    color: png::ColorType,
    depth: png::BitDepth,
    bytes: &[u8],
) -> io::Result<()> {
    let file = BufWriter::new(File::create(path)?);
    let mut enc = png::Encoder::new(file, w, h);
    enc.set_color(color);
    enc.set_depth(depth);
    enc.set_compression(png::Compression::Fast);
    let mut writer = enc.write_header()?;
    writer.write_image_data(bytes)?;
    writer.finish()?;
    Ok(())
}

/// Writes 8-bit sRGB data (3 bytes a pixel, row-major) as an RGB PNG.
pub fn write_png_rgb8(
    path: impl AsRef<Path>,
    width: usize,
    height: usize,
    rgb: &[u8],
) -> io::Result<()> {
    let (w, h) = check(width, height, 3, rgb.len(), "the RGB image")?;
    write(
        path.as_ref(),
        w,
        h,
        png::ColorType::Rgb,
        png::BitDepth::Eight,
        rgb,
    )
}

/// Writes 16-bit gray samples as a PNG (big-endian, as PNG stores them).
pub fn write_png_gray16(
    path: impl AsRef<Path>,
    width: usize,
    height: usize,
    gray: &[u16],
) -> io::Result<()> {
    let (w, h) = check(width, height, 1, gray.len(), "the gray image")?;
    let bytes: Vec<u8> = gray.iter().flat_map(|v| v.to_be_bytes()).collect();
    write(
        path.as_ref(),
        w,
        h,
        png::ColorType::Grayscale,
        png::BitDepth::Sixteen,
        &bytes,
    )
}

/// Writes a height map in [0, 1] as a 16-bit gray PNG (values clamped).
pub fn write_png_height16(
    path: impl AsRef<Path>,
    width: usize,
    height: usize,
    z: &[f32],
) -> io::Result<()> {
    let g: Vec<u16> = z
        .iter()
        .map(|&v| (v.clamp(0.0, 1.0) * 65535.0).round() as u16)
        .collect();
    write_png_gray16(path, width, height, &g)
}

/// Writes a label map as a gray PNG whose values are the labels: 8-bit when
/// every label is at most 255, else 16-bit; labels above 65535 are an error.
pub fn write_png_labels(
    path: impl AsRef<Path>,
    width: usize,
    height: usize,
    labels: &[u32],
) -> io::Result<()> {
    let (w, h) = check(width, height, 1, labels.len(), "the label map")?;
    let max = labels.iter().copied().max().unwrap_or(0);
    if max <= 255 {
        let bytes: Vec<u8> = labels.iter().map(|&l| l as u8).collect();
        write(
            path.as_ref(),
            w,
            h,
            png::ColorType::Grayscale,
            png::BitDepth::Eight,
            &bytes,
        )
    } else if max <= 65535 {
        let g: Vec<u16> = labels.iter().map(|&l| l as u16).collect();
        write_png_gray16(path, width, height, &g)
    } else {
        Err(io::Error::new(
            io::ErrorKind::InvalidInput,
            format!("label {max} does not fit a 16-bit PNG (at most 65535)"),
        ))
    }
}

impl crate::Painting {
    /// Writes the 8-bit sRGB image as an RGB PNG (the `rgb` layer must be rendered).
    pub fn write_image_png(&self, path: impl AsRef<Path>) -> io::Result<()> {
        write_png_rgb8(path, self.width, self.height, &self.rgb)
    }

    /// Writes the label map as a gray PNG (see [`write_png_labels`]).
    pub fn write_labels_png(&self, path: impl AsRef<Path>) -> io::Result<()> {
        write_png_labels(path, self.width, self.height, &self.labels)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn read(path: &Path) -> (png::OutputInfo, Vec<u8>) {
        let dec = png::Decoder::new(io::BufReader::new(File::open(path).unwrap()));
        let mut reader = dec.read_info().unwrap();
        let mut buf = vec![0; reader.output_buffer_size().unwrap()];
        let info = reader.next_frame(&mut buf).unwrap();
        buf.truncate(info.buffer_size());
        (info, buf)
    }

    #[test]
    fn round_trips() {
        let dir = std::env::temp_dir().join(format!("rilievo-synth-png-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let rgb: Vec<u8> = (0..4 * 3 * 3).map(|i| (i * 7) as u8).collect();
        let p = dir.join("rgb.png");
        write_png_rgb8(&p, 4, 3, &rgb).unwrap();
        let (info, data) = read(&p);
        assert_eq!(
            (info.width, info.height, info.color_type),
            (4, 3, png::ColorType::Rgb)
        );
        assert_eq!(data, rgb);

        let small = vec![0u32, 1, 2, 255, 7, 9];
        let p = dir.join("l8.png");
        write_png_labels(&p, 3, 2, &small).unwrap();
        let (info, data) = read(&p);
        assert_eq!(info.bit_depth, png::BitDepth::Eight);
        assert_eq!(data, vec![0, 1, 2, 255, 7, 9]);

        let big = vec![0u32, 1, 300, 65535];
        let p = dir.join("l16.png");
        write_png_labels(&p, 2, 2, &big).unwrap();
        let (info, data) = read(&p);
        assert_eq!(info.bit_depth, png::BitDepth::Sixteen);
        let back: Vec<u32> = data
            .chunks(2)
            .map(|c| u32::from(u16::from_be_bytes([c[0], c[1]])))
            .collect();
        assert_eq!(back, big);

        assert!(write_png_labels(&p, 2, 2, &[0, 1, 2, 70000]).is_err());
        assert!(write_png_rgb8(&p, 4, 4, &rgb).is_err());

        let room = crate::room(2, 60, 40);
        room.write_image_png(dir.join("room.png")).unwrap();
        room.write_labels_png(dir.join("room_labels.png")).unwrap();
        let (info, data) = read(&dir.join("room_labels.png"));
        assert_eq!((info.width, info.height), (60, 40));
        assert_eq!(
            data.iter().map(|&l| u32::from(l)).collect::<Vec<_>>(),
            room.labels
        );
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
