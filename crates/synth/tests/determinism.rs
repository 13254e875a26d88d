//! Same seed, byte-identical output; another seed, another scene.

mod common;

use std::path::{Path, PathBuf};

use monoba_synth::{generate, SynthConfig};

/// Every file under `root`, relative, sorted.
fn files(root: &Path) -> Vec<PathBuf> {
    fn walk(dir: &Path, root: &Path, out: &mut Vec<PathBuf>) {
        for e in std::fs::read_dir(dir).expect("read_dir") {
            let p = e.expect("entry").path();
            if p.is_dir() {
                walk(&p, root, out);
            } else {
                out.push(p.strip_prefix(root).expect("prefix").to_path_buf());
            }
        }
    }
    let mut out = Vec::new();
    walk(root, root, &mut out);
    out.sort();
    out
}

#[test]
fn same_seed_same_bytes_other_seed_other_scene() {
    same_seed_same_bytes(SynthConfig {
        seed: 42,
        lidar_azimuth_step_deg: 1.0,
        ..common::small(64, 32, 2, 3)
    });
}

#[test]
fn randomised_mixed_worlds_are_deterministic_too() {
    same_seed_same_bytes(SynthConfig {
        seed: 42,
        lidar_azimuth_step_deg: 1.0,
        style: monoba_synth::WorldStyle::Mixed,
        randomize: true,
        ..common::small(64, 32, 2, 3)
    });
}

fn same_seed_same_bytes(cfg: SynthConfig) {
    let dir = tempfile::tempdir().expect("tempdir");
    let (a, b, c) = (
        dir.path().join("a"),
        dir.path().join("b"),
        dir.path().join("c"),
    );
    generate(&cfg, &a).expect("generate a");
    generate(&cfg, &b).expect("generate b");
    generate(
        &SynthConfig {
            seed: 43,
            ..cfg.clone()
        },
        &c,
    )
    .expect("generate c");

    let list = files(&a);
    assert_eq!(list, files(&b), "same seed, different file lists");
    assert_eq!(list, files(&c), "the layout must not depend on the seed");
    // 3 calib + marker + 3 splits + per drive (4 + 2 timestamps, dataformat, poses)
    // + per frame (2 images, depth, mask, scan, oxts).
    assert_eq!(list.len(), 3 + 1 + 3 + 2 * 8 + 6 * 6, "{list:#?}");
    for f in &list {
        let (x, y) = (
            std::fs::read(a.join(f)).expect("read a"),
            std::fs::read(b.join(f)).expect("read b"),
        );
        assert!(
            x == y,
            "{} differs between two runs with seed 42",
            f.display()
        );
    }
    let images: Vec<_> = list
        .iter()
        .filter(|f| f.to_string_lossy().contains("image_02"))
        .filter(|f| f.extension().is_some_and(|e| e == "png"))
        .collect();
    assert_eq!(images.len(), 6);
    for f in images {
        let (x, y) = (
            std::fs::read(a.join(f)).expect("read a"),
            std::fs::read(c.join(f)).expect("read c"),
        );
        assert!(x != y, "{} is the same for seeds 42 and 43", f.display());
    }
}

#[test]
fn shaded_congested_worlds_are_deterministic_too() {
    same_seed_same_bytes(SynthConfig {
        seed: 42,
        lidar_azimuth_step_deg: 1.0,
        style: monoba_synth::WorldStyle::Mixed,
        shadows: true,
        congestion: 1.0,
        ..common::small(64, 32, 2, 3)
    });
}

/// A one-drive world at `cfg` and again at `varied`: asserts that every depth file is the
/// same bytes in both, and returns each camera-2 image pair (name, at `cfg`, at `varied`).
fn images_with_the_same_depth(
    cfg: &SynthConfig,
    varied: &SynthConfig,
) -> Vec<(String, image::RgbImage, image::RgbImage)> {
    let dir = tempfile::tempdir().expect("tempdir");
    let (a, b) = (dir.path().join("a"), dir.path().join("b"));
    generate(cfg, &a).expect("generate the first world");
    generate(varied, &b).expect("generate the varied world");
    let (mut depth_files, mut images) = (0, Vec::new());
    for f in files(&a) {
        let name = f.to_string_lossy().to_string();
        if name.contains("depth") {
            depth_files += 1;
            let same = std::fs::read(a.join(&f)).unwrap() == std::fs::read(b.join(&f)).unwrap();
            assert!(same, "{name}: the variation changed the depth");
        }
        if name.contains("image_02") && name.ends_with(".png") {
            let open = |root: &Path| image::open(root.join(&f)).unwrap().to_rgb8();
            images.push((name, open(&a), open(&b)));
        }
    }
    assert!(depth_files > 0, "no depth files under {}", a.display());
    assert!(
        !images.is_empty(),
        "no camera-2 images under {}",
        a.display()
    );
    images
}

fn one_small_drive() -> SynthConfig {
    SynthConfig {
        lidar: false,
        ..common::small(104, 32, 1, 5)
    }
}

#[test]
fn shadows_darken_the_images_and_leave_the_depth_alone() {
    let cfg = one_small_drive();
    let shaded = SynthConfig {
        shadows: true,
        ..cfg.clone()
    };
    let (mut darker, mut brighter) = (0usize, 0usize);
    for (_, a, b) in images_with_the_same_depth(&cfg, &shaded) {
        for (p, q) in a.pixels().zip(b.pixels()) {
            let (p, q) = (
                p.0.iter().map(|&v| v as u32).sum::<u32>(),
                q.0.iter().map(|&v| v as u32).sum::<u32>(),
            );
            darker += usize::from(q < p);
            brighter += usize::from(q > p);
        }
    }
    // Shadows take light away; the anti-aliasing of a shadow's edge never adds any.
    assert!(
        darker > 100 && brighter == 0,
        "{darker} darker, {brighter} brighter pixels"
    );
}

#[test]
fn exposure_brightens_and_saturates_the_images_and_leaves_the_depth_alone() {
    let cfg = one_small_drive();
    let exposed = SynthConfig {
        exposure: 2.0,
        ..cfg.clone()
    };
    let (mut white_before, mut white_after, mut darker) = (0usize, 0usize, 0usize);
    for (name, a, b) in images_with_the_same_depth(&cfg, &exposed) {
        for (p, q) in a.pixels().zip(b.pixels()) {
            for (&x, &y) in p.0.iter().zip(&q.0) {
                white_before += usize::from(x == 255);
                white_after += usize::from(y == 255);
                darker += usize::from(y < x);
                // Twice the light, up to white (1 of 255 for the rounding).
                let want = (2 * x as u32).min(255);
                assert!((y as u32).abs_diff(want) <= 1, "{name}: {x} became {y}");
            }
        }
    }
    assert_eq!(darker, 0);
    assert!(
        white_after > white_before + 100,
        "{white_before} white values before, {white_after} after"
    );
}

#[test]
fn survey_paint_changes_the_vehicles_colours_and_leaves_the_depth_alone() {
    let cfg = SynthConfig {
        style: monoba_synth::WorldStyle::Arterial,
        ..one_small_drive()
    };
    let painted = SynthConfig {
        survey_paint: true,
        ..cfg.clone()
    };
    let mut changed = 0usize;
    for (_, a, b) in images_with_the_same_depth(&cfg, &painted) {
        changed += a.pixels().zip(b.pixels()).filter(|(p, q)| p != q).count();
    }
    // The vehicles beside and ahead of the ego car cover a part of every image, not all of it.
    let total = 5 * 104 * 32;
    assert!(
        changed > 100 && changed < total / 2,
        "{changed} of {total} pixels changed"
    );
}

#[test]
fn the_marker_file_names_each_drives_drawn_style() {
    let dir = tempfile::tempdir().expect("tempdir");
    let marker = |cfg: &SynthConfig, name: &str| {
        let out = dir.path().join(name);
        generate(cfg, &out).expect("generate");
        std::fs::read_to_string(out.join(monoba_synth::MARKER_FILE)).expect("marker")
    };
    let base = SynthConfig {
        lidar: false,
        style: monoba_synth::WorldStyle::Arterial,
        ..common::small(32, 32, 3, 3)
    };
    let all = marker(
        &SynthConfig {
            congestion: 1.0,
            survey_paint: true,
            ..base.clone()
        },
        "congested",
    );
    let none = marker(&base, "free");
    let lines = |text: &str, word: &str| {
        text.lines()
            .filter(|l| l.contains("_sync: arterial, ") && l.contains(word))
            .count()
    };
    assert_eq!(lines(&all, "congested, survey paint"), 3, "{all}");
    assert_eq!(lines(&none, "lanes each way"), 3, "{none}");
    assert_eq!(lines(&none, "congested"), 0, "{none}");
    assert!(
        none.contains("2011_09_26_drive_0003_sync: arterial"),
        "{none}"
    );
}
