//! The synthetic GelSlim as ground truth: the pipeline must recover the
//! displacement the contact model put into the images.

use tactile::frame::SensorId;
use tactile::perception::grid::GridReducer;
use tactile::perception::{BLOCK, Mode, Pipeline, PipelineConfig, Representation};
use tactile::sensor::TactileSensor;
use tactile_sim::synthetic::{
    ContactLoad, Grasp, SyntheticConfig, SyntheticGelSlim, Wrench, apply_wrench,
};

/// Loads that exercise each part of the model: shear in both directions,
/// twist (curl), press (divergence), and a mix.
fn loads() -> Vec<(&'static str, ContactLoad)> {
    vec![
        (
            "shear u",
            ContactLoad {
                shear: [6.0, 0.0],
                normal: 0.0,
                torsion: 0.0,
            },
        ),
        (
            "shear v",
            ContactLoad {
                shear: [0.0, -5.0],
                normal: 0.0,
                torsion: 0.0,
            },
        ),
        (
            "twist",
            ContactLoad {
                shear: [0.0, 0.0],
                normal: 0.0,
                torsion: 0.03,
            },
        ),
        (
            "press",
            ContactLoad {
                shear: [0.0, 0.0],
                normal: 25.0,
                torsion: 0.0,
            },
        ),
        (
            "mixed",
            ContactLoad {
                shear: [3.0, 4.0],
                normal: 10.0,
                torsion: -0.02,
            },
        ),
    ]
}

/// Relative RMS error of the recovered grid over the interior cells (the
/// outer ring of cells is diluted by the zero padding in compat mode and
/// lies on the flow's border in every mode).
fn interior_relative_rms(got: &[f32], want: &[f32], rows: usize, cols: usize) -> f64 {
    let (mut err, mut norm) = (0.0f64, 0.0f64);
    for y in 1..rows - 1 {
        for x in 1..cols - 1 {
            for c in 0..2 {
                let i = (y * cols + x) * 2 + c;
                err += (f64::from(got[i]) - f64::from(want[i])).powi(2);
                norm += f64::from(want[i]).powi(2);
            }
        }
    }
    assert!(norm > 0.0, "the truth must not vanish in the interior");
    (err / norm).sqrt()
}

fn recovered_error(mode: Mode, seed: u64) -> Vec<(&'static str, f64)> {
    let config = PipelineConfig {
        mode,
        representation: Representation::ShearField,
        ..PipelineConfig::default()
    };
    let mut pipeline = Pipeline::new(config).unwrap();
    let mut left = SyntheticGelSlim::new(SyntheticConfig::new(SensorId::Left, seed)).unwrap();
    let mut right = SyntheticGelSlim::new(SyntheticConfig::new(SensorId::Right, seed + 1)).unwrap();
    let base_l = left.read().unwrap();
    let base_r = right.read().unwrap();
    pipeline.set_base(SensorId::Left, &base_l.image).unwrap();
    pipeline.set_base(SensorId::Right, &base_r.image).unwrap();
    let (rows, cols) = config.grid_size();
    let mut reducer = GridReducer::block_mean(320, 427, BLOCK).unwrap();
    let mut truth = vec![0.0f32; rows * cols * 2];
    let mut out = Vec::new();
    for (name, load) in loads() {
        left.set_load(load);
        // The right sensor sees the mirrored load, so both sides differ.
        let mirrored = ContactLoad {
            shear: [-load.shear[0], load.shear[1]],
            ..load
        };
        right.set_load(mirrored);
        let l = left.read().unwrap();
        let r = right.read().unwrap();
        pipeline.process(&l.image, &r.image).unwrap();
        for (sensor, side, current) in [
            (&left, SensorId::Left, load),
            (&right, SensorId::Right, mirrored),
        ] {
            let dense = sensor.true_flow(&ContactLoad::default(), &current);
            reducer.reduce(&dense, &mut truth).unwrap();
            let got = pipeline.grid_field(side).unwrap();
            out.push((name, interior_relative_rms(got, &truth, rows, cols)));
        }
    }
    out
}

#[test]
fn compat_mode_recovers_the_synthetic_displacement_within_8_percent() {
    // Measured 3.19-5.19 % over the five loads and two sides (seed 11);
    // 1.5x the largest, rounded up.
    let errors = recovered_error(Mode::Compat, 11);
    for (name, e) in &errors {
        eprintln!("compat {name}: relative RMS {:.2} %", e * 100.0);
        assert!(
            *e < 0.08,
            "compat {name}: relative RMS error {:.1} % >= 8 %",
            e * 100.0
        );
    }
}

#[test]
fn fast_mode_recovers_the_synthetic_displacement() {
    // Measured 4.24-6.50 % (seed 23): looser than compat, since it sees
    // half the pixels. 1.5x the largest, rounded up.
    let errors = recovered_error(Mode::Fast, 23);
    for (name, e) in &errors {
        eprintln!("fast {name}: relative RMS {:.2} %", e * 100.0);
        assert!(
            *e < 0.10,
            "fast {name}: relative RMS error {:.1} % >= 10 %",
            e * 100.0
        );
    }
}

#[test]
fn rendering_is_deterministic_by_seed() {
    let config = SyntheticConfig::new(SensorId::Left, 5);
    let mut a = SyntheticGelSlim::new(config.clone()).unwrap();
    let mut b = SyntheticGelSlim::new(config).unwrap();
    let load = ContactLoad {
        shear: [1.0, 2.0],
        normal: 4.0,
        torsion: 0.01,
    };
    a.set_load(load);
    b.set_load(load);
    for _ in 0..2 {
        assert_eq!(a.read().unwrap(), b.read().unwrap());
    }
    // A read (which reuses the noiseless image while the load holds) gives
    // the same bytes as a fresh render of that frame.
    let frame = a.read().unwrap();
    let mut rendered = vec![0u8; 320 * 427 * 3];
    a.render(&load, frame.seq, &mut rendered).unwrap();
    assert_eq!(frame.image.as_bytes(), &rendered[..]);
    let mut c = SyntheticGelSlim::new(SyntheticConfig::new(SensorId::Left, 6)).unwrap();
    c.set_load(load);
    c.read().unwrap();
    assert_ne!(
        c.read().unwrap().image,
        a.read().unwrap().image,
        "another seed, another gel"
    );
}

#[test]
fn noise_changes_frame_to_frame_but_not_the_mean() {
    let mut gel = SyntheticGelSlim::new(SyntheticConfig::new(SensorId::Right, 1)).unwrap();
    let f0 = gel.read().unwrap();
    let f1 = gel.read().unwrap();
    assert_ne!(f0.image, f1.image, "independent noise per frame");
    let diffs: Vec<f64> = f0
        .image
        .as_bytes()
        .iter()
        .zip(f1.image.as_bytes())
        .map(|(&a, &b)| f64::from(a) - f64::from(b))
        .collect();
    let mean = diffs.iter().sum::<f64>() / diffs.len() as f64;
    let var = diffs.iter().map(|d| (d - mean).powi(2)).sum::<f64>() / diffs.len() as f64;
    // Difference of two frames with sigma 1: sigma sqrt(2), less rounding.
    assert!(mean.abs() < 0.02, "noise mean {mean}");
    assert!(
        (var.sqrt() - 2f64.sqrt()).abs() < 0.2,
        "noise std of difference {}",
        var.sqrt()
    );

    let mut quiet = SyntheticConfig::new(SensorId::Right, 1);
    quiet.noise_sigma = 0.0;
    let mut gel = SyntheticGelSlim::new(quiet).unwrap();
    assert_eq!(gel.read().unwrap().image, gel.read().unwrap().image);
}

#[test]
fn normal_load_brightens_the_patch_and_lighting_scales_the_image() {
    let mut config = SyntheticConfig::new(SensorId::Left, 3);
    config.noise_sigma = 0.0;
    let gel = SyntheticGelSlim::new(config.clone()).unwrap();
    let mean = |img: &[u8]| img.iter().map(|&v| f64::from(v)).sum::<f64>() / img.len() as f64;
    let mut free = vec![0u8; 320 * 427 * 3];
    let mut pressed = free.clone();
    gel.render(&ContactLoad::default(), 0, &mut free).unwrap();
    gel.render(
        &ContactLoad {
            normal: 40.0,
            ..ContactLoad::default()
        },
        0,
        &mut pressed,
    )
    .unwrap();
    // 0.004/N × 40 N = 16 % at the centre, less away from it.
    let (m0, m1) = (mean(&free), mean(&pressed));
    assert!(m1 > m0 * 1.03 && m1 < m0 * 1.16, "brightness {m0} -> {m1}");

    config.lighting.brightness = 0.5;
    let dim = SyntheticGelSlim::new(config).unwrap();
    let mut half = free.clone();
    dim.render(&ContactLoad::default(), 0, &mut half).unwrap();
    assert!((mean(&half) / m0 - 0.5).abs() < 0.01);
}

#[test]
fn torsion_makes_curl_and_pressing_makes_divergence() {
    use tactile::perception::hhd::NaturalHhd;
    let gel = SyntheticGelSlim::new(SyntheticConfig::new(SensorId::Left, 9)).unwrap();
    let mut reducer = GridReducer::block_mean(320, 427, BLOCK).unwrap();
    let (rows, cols) = (reducer.grid_rows(), reducer.grid_cols());
    let hhd = NaturalHhd::<f64>::new(rows, cols, [1.0, 1.0]).unwrap();
    let centre = (rows / 2) * cols + cols / 2;
    let mut grid = vec![0.0f32; rows * cols * 2];
    let (mut div, mut curl) = (vec![0.0; rows * cols], vec![0.0; rows * cols]);
    let mut measure = |load: ContactLoad| {
        reducer
            .reduce(&gel.true_flow(&ContactLoad::default(), &load), &mut grid)
            .unwrap();
        let g: Vec<f64> = grid.iter().map(|&v| f64::from(v)).collect();
        hhd.div_curl(&g, &mut div, &mut curl);
        (div[centre], curl[centre])
    };
    let (d, c) = measure(ContactLoad {
        torsion: 0.05,
        ..ContactLoad::default()
    });
    assert!(c > 0.02 && d.abs() < 0.1 * c, "twist: div {d}, curl {c}");
    let (d, c) = measure(ContactLoad {
        normal: 30.0,
        ..ContactLoad::default()
    });
    assert!(d > 0.01 && c.abs() < 0.1 * d, "press: div {d}, curl {c}");
}

#[test]
fn a_wrench_reaches_the_fingers_through_their_mountings() {
    let mut left = SyntheticGelSlim::new(SyntheticConfig::new(SensorId::Left, 1)).unwrap();
    let mut right = SyntheticGelSlim::new(SyntheticConfig::new(SensorId::Right, 2)).unwrap();
    let grasp = Grasp::default();
    // Pushing the object along tool +x: the left gel (u = +x) shears +u, the
    // right gel (u = −x) shears −u; both keep the grip as normal load.
    apply_wrench(&mut left, &mut right, &grasp, &Wrench::force(4.0, 0.0, 0.0));
    let (l, r) = (left.load(), right.load());
    assert!(
        (l.shear[0] - 2.0).abs() < 1e-12 && l.shear[1].abs() < 1e-12,
        "{l:?}"
    );
    assert!(
        (r.shear[0] + 2.0).abs() < 1e-12 && r.shear[1].abs() < 1e-12,
        "{r:?}"
    );
    assert!((l.normal - grasp.grip_force_n).abs() < 1e-12);
    assert!((r.normal - grasp.grip_force_n).abs() < 1e-12);
    // Along the approach axis z, both gels shear +v.
    apply_wrench(
        &mut left,
        &mut right,
        &grasp,
        &Wrench::force(0.0, 0.0, -6.0),
    );
    assert!((left.load().shear[1] + 3.0).abs() < 1e-12);
    assert!((right.load().shear[1] + 3.0).abs() < 1e-12);
    // A mounting turned by 90° in the gel plane turns the shear with it.
    let mut config = SyntheticConfig::new(SensorId::Left, 1);
    config.mounting = config
        .mounting
        .rotated_in_plane(std::f64::consts::FRAC_PI_2);
    let mut turned = SyntheticGelSlim::new(config).unwrap();
    apply_wrench(
        &mut turned,
        &mut right,
        &grasp,
        &Wrench::force(4.0, 0.0, 0.0),
    );
    let t = turned.load();
    assert!(
        t.shear[0].abs() < 1e-12 && (t.shear[1].abs() - 2.0).abs() < 1e-12,
        "{t:?}"
    );
}

#[test]
fn bad_configurations_are_refused() {
    let mut config = SyntheticConfig::new(SensorId::Left, 1);
    config.rate_hz = 0.0;
    assert!(SyntheticGelSlim::new(config).is_err());
    let mut config = SyntheticConfig::new(SensorId::Left, 1);
    config.noise_sigma = f32::NAN;
    assert!(SyntheticGelSlim::new(config).is_err());
    let gel = SyntheticGelSlim::new(SyntheticConfig::new(SensorId::Left, 1)).unwrap();
    let err = gel
        .render(&ContactLoad::default(), 0, &mut [0u8; 10])
        .unwrap_err();
    assert_eq!(err.kind(), tactile::ErrorKind::Shape);
}
