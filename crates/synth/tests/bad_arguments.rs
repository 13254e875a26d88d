//! Bad arguments give errors that name the value or the path; a non-empty
//! output directory is refused without force.

mod common;

use monoba_synth::{generate, SynthConfig, SynthError, MARKER_FILE, SYNTH_DATE};

fn message(cfg: &SynthConfig) -> String {
    cfg.validate()
        .expect_err("config should be rejected")
        .to_string()
}

#[test]
fn invalid_configs_name_field_and_value() {
    let ok = common::small(64, 32, 2, 3);
    ok.validate().expect("baseline is valid");
    let cases: Vec<(SynthConfig, &[&str])> = vec![
        (
            SynthConfig {
                drives: 0,
                ..ok.clone()
            },
            &["drives = 0"],
        ),
        (
            SynthConfig {
                frames_per_drive: 0,
                ..ok.clone()
            },
            &["frames_per_drive = 0"],
        ),
        (
            SynthConfig {
                frames_per_drive: 2,
                ..ok.clone()
            },
            &["frames_per_drive = 2"],
        ),
        (
            SynthConfig {
                drives: 1,
                frames_per_drive: 4,
                ..ok.clone()
            },
            &["frames_per_drive = 4", "single drive"],
        ),
        (
            SynthConfig {
                width: 0,
                ..ok.clone()
            },
            &["width = 0"],
        ),
        (
            SynthConfig {
                height: 20,
                ..ok.clone()
            },
            &["height = 20", "32 to 4096"],
        ),
        (
            SynthConfig {
                width: 5000,
                ..ok.clone()
            },
            &["width = 5000"],
        ),
        (
            SynthConfig {
                width: 32,
                height: 96,
                ..ok.clone()
            },
            &["32x96", "aspect"],
        ),
        (
            SynthConfig {
                width: 4000,
                height: 400,
                ..ok.clone()
            },
            &["4000x400"],
        ),
        (
            SynthConfig {
                lidar_azimuth_step_deg: 0.0,
                ..ok.clone()
            },
            &["lidar_azimuth_step_deg = 0"],
        ),
        (
            SynthConfig {
                brightness_jitter: f64::NAN,
                ..ok.clone()
            },
            &["brightness_jitter = NaN"],
        ),
        (
            SynthConfig {
                congestion: 1.5,
                ..ok.clone()
            },
            &["congestion = 1.5", "share of the drives"],
        ),
        (
            SynthConfig {
                congestion: -0.1,
                ..ok.clone()
            },
            &["congestion = -0.1"],
        ),
        (
            SynthConfig {
                exposure: 0.0,
                ..ok.clone()
            },
            &["exposure = 0", "two stops"],
        ),
    ];
    for (cfg, needles) in cases {
        let m = message(&cfg);
        for n in needles {
            assert!(m.contains(n), "message {m:?} lacks {n:?}");
        }
    }
}

#[test]
fn generate_validates_before_touching_disk() {
    let dir = tempfile::tempdir().expect("tempdir");
    let out = dir.path().join("never");
    let cfg = SynthConfig {
        drives: 0,
        ..common::small(64, 32, 2, 3)
    };
    let e = generate(&cfg, &out).expect_err("zero drives");
    assert!(matches!(e, SynthError::InvalidConfig { .. }), "{e}");
    assert!(!out.exists(), "nothing may be written for a bad config");
}

#[test]
fn unwritable_or_non_directory_output_names_the_path() {
    let dir = tempfile::tempdir().expect("tempdir");
    let file = dir.path().join("a_file");
    std::fs::write(&file, b"x").expect("write");
    let cfg = SynthConfig {
        lidar: false,
        ..common::small(64, 32, 2, 3)
    };
    // A directory below a regular file cannot be created (even as root).
    let below = file.join("out");
    let e = generate(&cfg, &below).expect_err("cannot create below a file");
    assert!(matches!(e, SynthError::Io { .. }), "{e}");
    assert!(e.to_string().contains(&below.display().to_string()), "{e}");
    let e = generate(&cfg, &file).expect_err("a file is not a directory");
    assert!(e.to_string().contains(&file.display().to_string()), "{e}");
    assert!(matches!(e, SynthError::NotADirectory { .. }), "{e}");
}

#[test]
fn non_empty_output_needs_force_and_force_is_safe() {
    let dir = tempfile::tempdir().expect("tempdir");
    let out = dir.path().join("out");
    std::fs::create_dir(&out).expect("mkdir");
    std::fs::write(out.join("notes.txt"), b"mine").expect("write");
    let cfg = SynthConfig {
        lidar: false,
        ..common::small(64, 32, 2, 3)
    };

    let e = generate(&cfg, &out).expect_err("non-empty without force");
    assert!(matches!(e, SynthError::OutputNotEmpty { .. }), "{e}");
    assert!(e.to_string().contains(&out.display().to_string()), "{e}");

    let forced = SynthConfig {
        force: true,
        ..cfg.clone()
    };
    generate(&forced, &out).expect("force into a directory with unrelated files");
    assert_eq!(
        std::fs::read(out.join("notes.txt")).expect("kept"),
        b"mine",
        "force must keep unrelated files"
    );
    // A previous output: refused without force, replaced with force (a stale
    // frame from a longer earlier run disappears).
    let stale = out.join(SYNTH_DATE).join("stale.txt");
    std::fs::write(&stale, b"old").expect("write");
    assert!(matches!(
        generate(&cfg, &out),
        Err(SynthError::OutputNotEmpty { .. })
    ));
    generate(&forced, &out).expect("force over a previous output");
    assert!(!stale.exists(), "force should clear the previous output");
    assert!(out.join(MARKER_FILE).exists());

    // Something that looks like KITTI but carries no marker is never deleted.
    let kitti = dir.path().join("kitti");
    std::fs::create_dir_all(kitti.join(SYNTH_DATE)).expect("mkdir");
    let e = generate(&SynthConfig { force: true, ..cfg }, &kitti).expect_err("no marker");
    assert!(matches!(e, SynthError::NotSynthOutput { .. }), "{e}");
    assert!(
        e.to_string()
            .contains(&kitti.join(SYNTH_DATE).display().to_string()),
        "{e}"
    );
    assert!(kitti.join(SYNTH_DATE).exists());
}
