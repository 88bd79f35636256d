//! The real-data validation signal in training: calibrated samples triangulated
//! once and compared with the model's lift after every epoch, logged beside the
//! synthetic validation, and model selection by synthetic, real or both.

mod common;

use sta_tfm::data::dataset::{self, Dataset, SplitConfig};
use sta_tfm::data::rig::RigConfig;
use sta_tfm::infer::compare;
use sta_tfm::infer::validation::{RealSample, SampleSpec};
use sta_tfm::infer::Model;
use sta_tfm::model::LoadedModel;
use sta_tfm::train::run::{self, TrainConfig};
use sta_tfm::train::select::{self, CheckScore, EpochCheck, SelectBy};
use sta_tfm::{Device, Result};
use std::path::{Path, PathBuf};

fn sample_dir() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("examples/data/pose2sim")
}

#[test]
fn the_real_signal_is_compare_triangulations_number() {
    let s = RealSample::bundled(1000)
        .expect("the bundled sample is beside the sources")
        .unwrap();
    assert_eq!((s.name.as_str(), s.views.len()), ("pose2sim", 4));
    assert_eq!(
        s.triangulated.frames.len(),
        100,
        "every frame of the sample triangulates"
    );
    // The same number compare-triangulation reports for the same model and 2D.
    let model =
        Model::from_loaded(LoadedModel::init("sta-tfm", "tiny", &Device::Cpu, 1).unwrap()).unwrap();
    let mine = s.median_error_mm(&model).unwrap();
    let cams = compare::read_calibration(&sample_dir().join("Calib.toml")).unwrap();
    let lifted = model.lift(&s.views).unwrap();
    let theirs = compare::compare(&cams, &s.views, &lifted.poses).aligned_diff_mm_median;
    assert_eq!(mine, theirs);
    // Fewer frames: only those are triangulated and lifted.
    let short = RealSample::bundled(30).unwrap().unwrap();
    assert!(short.views.iter().all(|v| v.len() == 30));
    assert_eq!(short.triangulated.frames.len(), 30);
}

#[test]
fn sample_folders_and_their_calibration_are_named_or_refused() {
    let spec: SampleSpec = "some/dir:cams/Calib.toml".parse().unwrap();
    assert_eq!(spec.dir, PathBuf::from("some/dir"));
    assert_eq!(spec.calib, Some(PathBuf::from("cams/Calib.toml")));
    let d = sample_dir();
    let spec: SampleSpec = d.display().to_string().parse().unwrap();
    assert_eq!((spec.dir.clone(), spec.calib.clone()), (d.clone(), None));
    // The bundled folder holds Calib.toml and Calib.qca.txt: Calib.toml is taken.
    RealSample::open(&spec, 10).unwrap();
    // A folder with three of the four views: the counts are named.
    let tmp = std::env::temp_dir().join(format!("sta-realval-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&tmp);
    std::fs::create_dir_all(&tmp).unwrap();
    for v in 1..=3 {
        let to = tmp.join(format!("cam0{v}_json"));
        std::fs::create_dir_all(&to).unwrap();
        for e in std::fs::read_dir(d.join(format!("cam0{v}_json")))
            .unwrap()
            .take(5)
        {
            let e = e.unwrap();
            std::fs::copy(e.path(), to.join(e.file_name())).unwrap();
        }
    }
    let none = RealSample::open(
        &SampleSpec {
            dir: tmp.clone(),
            calib: None,
        },
        10,
    )
    .unwrap_err()
    .to_string();
    assert!(none.contains("0 calibration files"), "{none}");
    let spec = SampleSpec {
        dir: tmp.clone(),
        calib: Some(d.join("Calib.qca.txt")),
    };
    let err = RealSample::open(&spec, 10).unwrap_err().to_string();
    assert!(
        err.contains("4 cameras") && err.contains("3 views") && err.contains("cam03_json"),
        "{err}"
    );
}

#[test]
fn selection_scores_follow_the_choice() {
    let real = [CheckScore {
        name: "a".into(),
        mm: 80.0,
        seconds: 0.0,
    }];
    assert_eq!(select::score(SelectBy::Synthetic, 30.0, &real), 30.0);
    assert_eq!(select::score(SelectBy::Real, 30.0, &real), 80.0);
    assert_eq!(select::score(SelectBy::Both, 30.0, &real), 55.0);
    // Without real checks every choice is the synthetic validation; without that, the real one.
    for by in [SelectBy::Synthetic, SelectBy::Real, SelectBy::Both] {
        assert_eq!(select::score(by, 30.0, &[]), 30.0);
    }
    assert_eq!(select::score(SelectBy::Both, f64::NAN, &real), 80.0);
}

/// A check that reports a scripted score per epoch.
struct Scripted {
    scores: Vec<f64>,
    calls: usize,
}

impl EpochCheck for Scripted {
    fn name(&self) -> &str {
        "scripted"
    }
    fn measure(&mut self, model: LoadedModel) -> (LoadedModel, Result<Option<f64>>) {
        self.calls += 1;
        (model, Ok(Some(self.scores[self.calls - 1])))
    }
}

fn tiny_dataset() -> Dataset {
    let dir = std::env::temp_dir().join(format!("sta-realval-ds-{}", std::process::id()));
    if !dir.join("dataset.json").exists() {
        let clips = common::walk_clips(6, 40, 60);
        let rig = RigConfig {
            window: 9,
            stride: 9,
            ..Default::default()
        };
        let split = SplitConfig {
            test: 0.0,
            val: 0.34,
            ..Default::default()
        };
        dataset::write(&dir, &clips, &rig, &split, &mut |_, _| {}).unwrap();
    }
    Dataset::open(&dir).unwrap()
}

#[test]
fn best_is_chosen_by_the_real_score_when_asked_and_every_epoch_logs_it() {
    let ds = tiny_dataset();
    let scores = vec![50.0, 10.0, 30.0];
    for by in [SelectBy::Real, SelectBy::Synthetic] {
        let out = std::env::temp_dir().join(format!("sta-realval-{by:?}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&out);
        let cfg = TrainConfig {
            preset: "tiny".into(),
            epochs: 3,
            batch: 4,
            lr: 3e-3,
            select_by: by,
            ..Default::default()
        };
        let mut checks: Vec<Box<dyn EpochCheck>> = vec![
            Box::new(Scripted {
                scores: scores.clone(),
                calls: 0,
            }),
            Box::new(RealSample::bundled(40).unwrap().unwrap()),
        ];
        let r =
            run::train_with_checks(&cfg, &ds, &out, &Device::Cpu, None, None, &mut checks).unwrap();
        assert_eq!(r.log.len(), 3);
        for (l, s) in r.log.iter().zip(&scores) {
            assert_eq!(l.checks.len(), 2, "every check logged every epoch");
            assert_eq!(
                (l.checks[0].name.as_str(), l.checks[0].mm),
                ("scripted", *s)
            );
            assert_eq!(l.checks[1].name, "pose2sim");
            assert!(l.checks[1].mm.is_finite() && l.checks[1].mm > 0.0);
            let want = select::score(by, l.val_p_mpjpe_mm, &l.checks);
            assert_eq!(l.score_mm, Some(want));
        }
        // best: the first epoch, then each epoch whose score is below all before it.
        let mut low = f64::INFINITY;
        for l in &r.log {
            let s = l.score_mm.unwrap();
            assert_eq!(
                l.best,
                s < low,
                "epoch {}: score {s}, best so far {low}",
                l.epoch + 1
            );
            low = low.min(s);
        }
        for l in &r.log {
            let s = l.score_mm.unwrap();
            match by {
                SelectBy::Real => assert_eq!(s, 0.5 * (l.checks[0].mm + l.checks[1].mm)),
                _ => assert_eq!(s, l.val_p_mpjpe_mm),
            }
        }
        let csv = std::fs::read_to_string(out.join("epochs.csv")).unwrap();
        let head = csv.lines().next().unwrap();
        assert!(
            head.contains("val_p_mpjpe_mm,val_mpjpe_mm,scripted_mm,pose2sim_mm,score_mm,best"),
            "{head}"
        );
        assert_eq!(csv.lines().count(), 4);
        assert_eq!(
            &std::fs::read(out.join("val_curve.png")).unwrap()[1..4],
            b"PNG"
        );
    }
}
