//! Writes part-coloured PNGs of the native and repacked layouts and prints
//! per-part pixel counts (a look at where the square goes).
use densebody_uvmap::{layout_for, Layout, MaskOptions, UvMapper};

fn main() {
    let m = densebody_body::default_model().unwrap();
    let out = std::env::args().nth(1).unwrap_or_else(|| "/tmp".into());
    for (name, kind) in [
        ("native", Layout::Native),
        ("repacked", Layout::Repacked { resolution: 256 }),
    ] {
        let layout = layout_for(&m, kind).unwrap();
        let mapper = UvMapper::new(&m, &layout, 256).unwrap();
        let masks = mapper.loss_masks(&m, MaskOptions::default()).unwrap();
        let mut img = image::RgbImage::new(256, 256);
        for (p, &part) in masks.part.iter().enumerate() {
            let c = if part == u8::MAX {
                [0, 0, 0]
            } else {
                let h = part as u32 * 2654435761;
                [
                    (h >> 8) as u8 | 64,
                    (h >> 16) as u8 | 64,
                    (h >> 24) as u8 | 64,
                ]
            };
            img.put_pixel((p % 256) as u32, (p / 256) as u32, image::Rgb(c));
        }
        img.save(format!("{out}/uv_{name}.png")).unwrap();
        println!("{name}: coverage {:.3}", mapper.raster.coverage());
        for (k, n) in masks.part_names.iter().enumerate() {
            print!("{n}={} ", masks.part_pixels[k]);
        }
        println!();
    }
}
