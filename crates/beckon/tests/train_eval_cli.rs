//! `beckon train` and `beckon eval` end to end on the numpy-written fixtures (few epochs).
#![allow(clippy::unwrap_used, clippy::expect_used)] // a test fails loudly on purpose

use std::path::{Path, PathBuf};
use std::process::Command;

use serde_json::Value as Json;

fn beckon(args: &[&str]) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_beckon")).args(args).output().unwrap()
}

fn fixtures() -> String {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../dataset/tests/fixtures").display().to_string()
}

fn tmp(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("beckon-cli-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

#[test]
fn cross_subject_writes_the_report_the_issue_specifies() {
    let out = tmp("eval");
    let o = beckon(&[
        "eval",
        "cross-subject",
        "--data",
        &fixtures(),
        "--folds",
        "3",
        "--arch",
        "gru",
        "--epochs",
        "2",
        "--validation-share",
        "0.5",
        "--tune-rule",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let report: Json = serde_json::from_str(&std::fs::read_to_string(out.join("report.json")).unwrap()).unwrap();
    assert_eq!(report["protocol"], "cross-subject");
    // Each split's rules on its validation session: the front and the chosen rule on it.
    for s in report["configs"]["gru/multimodal"]["splits"].as_array().unwrap() {
        let curve = &s["rule_curve"];
        assert!(!curve["front"].as_array().unwrap().is_empty() && curve["chosen"]["rule"]["tau"].is_number(), "{curve}");
    }
    let c = &report["configs"]["gru/multimodal"];
    for key in ["frame_auroc", "frame_macro_f1", "frame_bal_acc", "window_auroc", "window_macro_f1", "window_bal_acc"] {
        assert_eq!(c[key]["folds"].as_array().unwrap().len(), 3, "{key}");
        // AUROC is undefined (null) on a fold whose scored frames are all one class, as here.
        let defined = c[key]["mean"].is_number() && c[key]["sd"].is_number();
        assert!(defined || (key.ends_with("auroc") && c[key]["mean"].is_null()), "{key}: {}", c[key]);
    }
    // Every session is tested exactly once.
    let mut tested: Vec<String> = c["splits"]
        .as_array()
        .unwrap()
        .iter()
        .flat_map(|s| s["test_sessions"].as_array().unwrap().iter().map(|v| v.as_str().unwrap().to_owned()))
        .collect();
    tested.sort();
    assert_eq!(tested, vec!["20250507_120000", "20250723_093000", "20250730_170000"]);
    assert!(report["machine"]["cores"].is_number() && report["seed"] == 42);
    let md = std::fs::read_to_string(out.join("report.md")).unwrap();
    assert!(md.contains("| gru/multimodal |"));
    for png in [
        "precision_recall_vs_tau.png",
        "onset_aligned.png",
        "confusion_gru_multimodal.png",
        "operating_curve_gru_multimodal.png",
        "losses_gru_multimodal.png",
    ] {
        let bytes = std::fs::read(out.join(png)).unwrap();
        assert_eq!(&bytes[1..4], b"PNG", "{png}");
    }
    std::fs::remove_dir_all(out).unwrap();
}

#[test]
fn augment_none_and_rvae_run_side_by_side_on_the_same_splits() {
    let out = tmp("eval-aug");
    let o = beckon(&[
        "eval",
        "cross-subject",
        "--data",
        &fixtures(),
        "--folds",
        "3",
        "--arch",
        "gru",
        "--epochs",
        "1",
        "--augment",
        "none,rvae",
        "--rvae-epochs",
        "2",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let report: Json = serde_json::from_str(&std::fs::read_to_string(out.join("report.json")).unwrap()).unwrap();
    let configs = report["configs"].as_object().unwrap();
    assert_eq!(configs.keys().collect::<Vec<_>>(), ["gru/multimodal", "gru/multimodal+rvae"]);
    let sessions = |k: &str| -> Vec<Json> { configs[k]["splits"].as_array().unwrap().iter().map(|s| s["test_sessions"].clone()).collect() };
    assert_eq!(sessions("gru/multimodal"), sessions("gru/multimodal+rvae"));
    let md = std::fs::read_to_string(out.join("report.md")).unwrap();
    assert!(md.contains("without vs with (delta = with - without)"), "{md}");
    std::fs::remove_dir_all(out).unwrap();
}

#[test]
fn train_writes_a_checkpoint_and_bad_flags_are_refused() {
    let out = tmp("train");
    let ckpt = out.join("m.bkn");
    // The fixtures' tracks last about a second: too short for the default's 10 Hz clock, which
    // says so in seconds; stepped per frame they train.
    let o = beckon(&["train", "--data", &fixtures(), "--epochs", "1", "--out", ckpt.to_str().unwrap()]);
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(1), "{err}");
    assert!(err.contains("on the model's 10 Hz clock a track needs 1.40 s") && err.trim_end().lines().count() == 1, "{err}");
    assert!(!ckpt.exists());
    let lstm = |to: &Path| {
        let fx = fixtures();
        let args = ["train", "--data", &fx, "--arch", "lstm", "--features", "pose", "--stepping", "per-frame", "--epochs", "2", "--out"];
        beckon(&[&args[..], &[to.to_str().unwrap()]].concat())
    };
    let o = lstm(&ckpt);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let c = beckon_models::checkpoint::load(&ckpt).unwrap();
    assert_eq!(c.header.features, beckon_features::FeatureSet::Pose);
    assert_eq!(c.header.model.d_input, 51);
    assert_eq!(c.header.model.d_hidden, 256, "the paper's pose-only width");
    assert_eq!(c.header.training["epochs_run"], 2);
    // The same training again writes the same bytes (burn's random parameter ids are numbered).
    let again = out.join("again.bkn");
    let o = lstm(&again);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert!(std::fs::read(&again).unwrap() == std::fs::read(&ckpt).unwrap(), "two identical trainings, two different files");

    let o =
        beckon(&["train", "--data", &fixtures(), "--recipe", "paper", "--tune-threshold", "--out", out.join("x.bkn").to_str().unwrap()]);
    assert_eq!(o.status.code(), Some(1));
    assert!(String::from_utf8_lossy(&o.stderr).contains("--validation-share"));
    assert!(!out.join("x.bkn").exists());
    // The default recipe needs validation sessions: turning them off says which recipe does not.
    let o = beckon(&["train", "--data", &fixtures(), "--validation-share", "0", "--out", out.join("x.bkn").to_str().unwrap()]);
    assert_eq!(o.status.code(), Some(1));
    assert!(String::from_utf8_lossy(&o.stderr).contains("--recipe paper"), "{}", String::from_utf8_lossy(&o.stderr));
    // A stress that does not exist is refused in one line that names only stresses that do.
    let o = beckon(&[
        "eval",
        "cross-subject",
        "--data",
        &fixtures(),
        "--stress",
        "camera-30fps-no-clock",
        "--out",
        out.join("e").to_str().unwrap(),
    ]);
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(2), "{err}");
    assert!(err.contains("`camera-30fps-no-clock` is not a stress") && err.contains("camera-Nfps (N from 1 to 240)"), "{err}");
    assert!(!err.contains("no-clock (N"), "{err}");
    assert!(!out.join("e").exists());
    std::fs::remove_dir_all(out).unwrap();
}

/// `beckon train --data DIR` with no other flag makes what models/default.bkn is made with, and
/// says so in the checkpoint; `--recipe paper` the paper's model; flags beside a recipe win.
#[test]
fn recipes_by_name_and_flags_over_them() {
    let out = tmp("recipes");
    let shipped =
        beckon_models::checkpoint::load(Path::new(env!("CARGO_MANIFEST_DIR")).join("../../models/default.bkn").as_path()).unwrap().header;
    let train_on = |data: &str, name: &str, flags: &[&str]| {
        let ckpt = out.join(name);
        let o =
            beckon(&[&["train", "--data", data, "--epochs", "1", "--threads", "1", "--out", ckpt.to_str().unwrap()][..], flags].concat());
        assert!(o.status.success(), "{name}: {}", String::from_utf8_lossy(&o.stderr));
        beckon_models::checkpoint::load(&ckpt).unwrap().header
    };
    let train = |name: &str, flags: &[&str]| train_on(&fixtures(), name, flags);
    // The default on the release (the fixtures' tracks are too short for its clock).
    let release = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../../shared/data/mint-rvae/Env1_2");
    if release.is_dir() {
        let d = train_on(release.to_str().unwrap(), "default.bkn", &[]);
        assert_eq!(d.training["recipe"], "default");
        // The shipped model's backbone, features, size and decision-making, fitted on the data.
        assert_eq!((d.model.arch, d.features, d.model.d_hidden), (shipped.model.arch, shipped.features, shipped.model.d_hidden));
        assert!(!d.training["validation_sessions"].as_array().unwrap().is_empty());
        assert!(
            d.engagement.is_some() && d.temperature.is_some(),
            "rule tuned and temperature fitted: {:?} {:?}",
            d.engagement,
            d.temperature
        );
        // Stepped as the shipped model is, on its clock, trained for its camera rates.
        assert_eq!((d.stepping, d.rate_hz, &d.camera_rates), (shipped.stepping, shipped.rate_hz, &shipped.camera_rates));
        // Its clock is 10 Hz; the card still says the rate the release was recorded at.
        assert_eq!((d.training["data_rate_hz"].as_f64(), shipped.training["data_rate_hz"].as_f64()), (Some(28.0), Some(28.0)));
        let card = beckon(&["models", "card", Path::new(env!("CARGO_MANIFEST_DIR")).join("../../models/default.bkn").to_str().unwrap()]);
        let card = String::from_utf8_lossy(&card.stdout);
        assert!(
            card.contains(
                "  data rate: frames recorded at 28 fps (no frame times: taken at the release's walking-cadence estimate, 25-30 fps)\n"
            ),
            "{card}"
        );
    } else {
        assert!(std::env::var_os("CI").is_none(), "CI must have ../shared");
    }
    let p = train("paper.bkn", &["--recipe", "paper"]);
    assert_eq!(p.training["recipe"], "paper");
    assert_eq!((p.model.arch, p.features), (beckon_models::Arch::Transformer, beckon_features::FeatureSet::Multimodal));
    assert!(p.training["validation_sessions"].as_array().unwrap().is_empty() && p.engagement.is_none() && p.temperature.is_none());
    let o = train("over.bkn", &["--features", "pose-geometry", "--hidden", "32", "--stepping", "per-frame"]);
    assert_eq!(
        (o.features, o.model.d_hidden, o.training["recipe"].as_str(), o.stepping),
        (beckon_features::FeatureSet::PoseGeometry, 32, Some("default"), Some(beckon_models::Stepping::PerFrame))
    );
    assert!(o.engagement.is_some());
    // The card says which recipe.
    let card = beckon(&["models", "card", out.join("paper.bkn").to_str().unwrap()]);
    assert!(String::from_utf8_lossy(&card.stdout).contains("  recipe: paper\n"), "{}", String::from_utf8_lossy(&card.stdout));
    std::fs::remove_dir_all(out).unwrap();
}

/// `beckon train` and the protocols' split share one training path: the checkpoint the CLI
/// writes has the weights, threshold and validation sessions that `fit` gives in process.
#[test]
fn train_and_the_protocols_fit_give_the_same_model() {
    beckon_models::set_threads(1);
    let out = tmp("same-fit");
    let ckpt = out.join("m.bkn");
    let args = ["--recipe", "paper", "--arch", "gru", "--epochs", "2", "--validation-share", "0.5", "--threads", "1"];
    let o = beckon(&[&["train", "--data", &fixtures(), "--tune-threshold", "--out", ckpt.to_str().unwrap()][..], &args].concat());
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let c = beckon_models::checkpoint::load(&ckpt).unwrap();

    let sessions = beckon_dataset::DatasetSource::open(Path::new(&fixtures())).unwrap().load_all(|_| {}).unwrap();
    let seqs = beckon_features::track_sequences(&sessions).unwrap();
    let t = &c.header.training;
    let cfg = beckon_evaluation::ExperimentConfig {
        tune_threshold: true,
        validation_share: 0.5,
        ..beckon_evaluation::ExperimentConfig::new(
            c.header.model.clone(),
            c.header.features,
            serde_json::from_value(t["settings"].clone()).unwrap(),
            t["train_stride"].as_u64().unwrap() as usize,
        )
    };
    let fitted = beckon_evaluation::fit(&seqs, &cfg, &mut |_| {}).unwrap();
    assert!(!fitted.validation_sessions.is_empty());
    assert_eq!(t["validation_sessions"], serde_json::json!(fitted.validation_sessions));
    assert_eq!(c.header.threshold, fitted.threshold);
    assert_eq!(c.header.standardiser, fitted.standardiser);
    let (_, from_cli) = beckon_evaluation::protocol::scores(&c.model, &seqs, &c.header.standardiser, cfg.features);
    let (_, in_process) = beckon_evaluation::protocol::scores(&fitted.model, &seqs, &fitted.standardiser, cfg.features);
    assert!(!from_cli.is_empty());
    assert_eq!(
        from_cli.iter().map(|p| p.to_bits()).collect::<Vec<_>>(),
        in_process.iter().map(|p| p.to_bits()).collect::<Vec<_>>(),
        "same weights"
    );

    // Validation sessions are held out only when something uses them, as in `eval`.
    let o = beckon(&[&["train", "--data", &fixtures(), "--out", ckpt.to_str().unwrap()][..], &args].concat());
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let c = beckon_models::checkpoint::load(&ckpt).unwrap();
    assert_eq!(c.header.training["validation_sessions"], serde_json::json!([]));
    std::fs::remove_dir_all(out).unwrap();
}

#[test]
fn rvae_train_then_realism_by_session_and_the_real_halves_calibration() {
    let out = tmp("realism");
    let model = out.join("fx.rvae");
    let o = beckon(&["rvae", "train", "--data", &fixtures(), "--out", model.to_str().unwrap(), "--rvae-epochs", "2", "--stride", "1"]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let realism = |dir: &str, extra: &[&str]| -> std::process::Output {
        let d = out.join(dir);
        let data = fixtures();
        let mut args = vec![
            "rvae",
            "realism",
            "--data",
            &data,
            "--model",
            model.to_str().unwrap(),
            "--epochs",
            "1",
            "--tsne-points",
            "5",
            "--out",
            d.to_str().unwrap(),
        ];
        args.extend_from_slice(extra);
        beckon(&args)
    };
    let o = realism("a", &["--split", "sessions", "--latent", "posterior"]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let j: Json = serde_json::from_str(&std::fs::read_to_string(out.join("a/realism.json")).unwrap()).unwrap();
    assert_eq!(j["discriminator"]["split_by"], "sessions");
    assert_eq!(j["latent"], "posterior");
    let acc = j["accuracy"].as_f64().unwrap();
    assert!((0.0..=1.0).contains(&acc) && (j["discriminative_score"].as_f64().unwrap() - (0.5 - acc).abs()).abs() < 1e-12);
    let o = realism("b", &["--real-halves"]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert!(String::from_utf8_lossy(&o.stdout).starts_with("real, even tracks vs real, odd tracks"));
    let j: Json = serde_json::from_str(&std::fs::read_to_string(out.join("b/realism.json")).unwrap()).unwrap();
    assert_eq!(j["real_halves"], true);
    // Flags that would be ignored are refused, and nothing is written.
    let o = realism("c", &["--real-halves", "--split", "sessions"]);
    assert!(!o.status.success() && String::from_utf8_lossy(&o.stderr).contains("--real-halves"));
    assert!(!out.join("c").exists());

    // The decoder with a latent per step: saved with its size, and drawn through the
    // observation model fitted on its reconstructions.
    let stepped = out.join("stepped.rvae");
    let o = beckon(&[
        "rvae",
        "train",
        "--data",
        &fixtures(),
        "--out",
        stepped.to_str().unwrap(),
        "--rvae-epochs",
        "2",
        "--stride",
        "1",
        "--rvae-step-latent",
        "3",
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let (header, _) = beckon_models::load_rvae(&stepped).unwrap();
    assert_eq!(header.model.d_step_latent, 3);
    assert!(header.training["final"]["step_kl"].as_f64().unwrap() > 0.0, "{}", header.training["final"]);
    let d = out.join("d");
    let data = fixtures();
    let args = ["rvae", "realism", "--data", &data, "--model", stepped.to_str().unwrap(), "--epochs", "1", "--tsne-points", "5"];
    let o = beckon(
        &[
            &args[..],
            &["--sampler", "lost,coordinates,face,emotion,bootstrap,confidence-marginals", "--out", d.to_str().unwrap(), "--json"],
        ]
        .concat(),
    );
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let j: Json = serde_json::from_str(&std::fs::read_to_string(d.join("realism.json")).unwrap()).unwrap();
    assert!((0.0..=1.0).contains(&j["accuracy"].as_f64().unwrap()));
    // The part implies confidences, drawn through their marginals.
    assert_eq!(
        (&j["sampler"]["confidences"], &j["sampler"]["confidence_marginals"]),
        (&Json::Bool(true), &Json::Bool(true)),
        "{}",
        j["sampler"]
    );
    std::fs::remove_dir_all(out).unwrap();
}

/// A dataset whose scenes are unknown can be the test side of cross-scene: without
/// `--test-scenes`, every session of `--test-data` is tested.
#[test]
fn cross_scene_tests_every_session_of_a_dataset_without_scenes() {
    let out = tmp("cross-scene-any");
    let other = out.join("other");
    let o = beckon(&["data", "convert", &fixtures(), "--out", other.to_str().unwrap()]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    // Forget the scenes, as a dataset extracted from a new camera has none.
    let manifest = other.join("beckon-dataset.json");
    let mut m: Json = serde_json::from_str(&std::fs::read_to_string(&manifest).unwrap()).unwrap();
    for s in m["sessions"].as_array_mut().unwrap() {
        s["scene"] = Json::Null;
    }
    std::fs::write(&manifest, serde_json::to_string(&m).unwrap()).unwrap();
    let report = out.join("report");
    let args = ["eval", "cross-scene", "--data", &fixtures(), "--train-scenes", "env1", "--arch", "gru", "--epochs", "1"];
    let o = beckon(&[&args[..], &["--test-data", other.to_str().unwrap(), "--out", report.to_str().unwrap()]].concat());
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let r: Json = serde_json::from_str(&std::fs::read_to_string(report.join("report.json")).unwrap()).unwrap();
    let split = &r["configs"]["gru/multimodal"]["splits"][0];
    let tested: Vec<&str> = split["test_sessions"].as_array().unwrap().iter().map(|v| v.as_str().unwrap()).collect();
    assert_eq!(tested, ["test:20250507_120000", "test:20250723_093000", "test:20250730_170000"]);
    // With scenes asked for, the same dataset has none to offer: a one-line error.
    let o = beckon(
        &[&args[..], &["--test-data", other.to_str().unwrap(), "--test-scenes", "env2", "--out", report.to_str().unwrap()]].concat(),
    );
    assert_eq!(o.status.code(), Some(1));
    assert!(String::from_utf8_lossy(&o.stderr).contains("no test session in scenes [\"env2\"]"));
    // Neither --test-scenes nor --test-data: refused by the command line.
    let o = beckon(&[&args[..], &["--out", report.to_str().unwrap()]].concat());
    assert_eq!(o.status.code(), Some(2));
    // --recipe rvae: the paper's model rebalanced with MINT-RVAE, fitted on the training side;
    // refused where nothing is rebalanced.
    let rvae = out.join("rvae");
    let o = beckon(
        &[&args[..], &["--recipe", "rvae", "--rvae-epochs", "1", "--test-data", other.to_str().unwrap(), "--out", rvae.to_str().unwrap()]]
            .concat(),
    );
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let r: Json = serde_json::from_str(&std::fs::read_to_string(rvae.join("report.json")).unwrap()).unwrap();
    let keys: Vec<&String> = r["configs"].as_object().unwrap().keys().collect();
    assert_eq!(keys, ["gru/multimodal+rvae"]);
    let c = &r["configs"]["gru/multimodal+rvae"];
    assert!(c["settings"]["augment"].is_object() && c["settings"]["augment"].get("sampler").is_none(), "{}", c["settings"]);
    assert!(c["splits"][0]["rvae_sessions"].as_array().unwrap().iter().all(|s| !s.as_str().unwrap().starts_with("test:")));
    let o = beckon(&["train", "--data", &fixtures(), "--recipe", "rvae", "--out", out.join("no.bkn").to_str().unwrap()]);
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(o.status.code() == Some(1) && err.contains("`train` does not rebalance") && err.trim_end().lines().count() == 1, "{err}");
    std::fs::remove_dir_all(out).unwrap();
}

fn report(dir: &Path) -> Json {
    serde_json::from_str(&std::fs::read_to_string(dir.join("report.json")).unwrap()).unwrap()
}

#[test]
fn two_datasets_whose_ids_collide_train_and_are_scored_as_one() {
    let out = tmp("two-datasets");
    let ckpt = out.join("both.bkn");
    let fx = fixtures();
    let args = [
        "train",
        "--data",
        &fx,
        "--data",
        &fx,
        "--data-share",
        "0.5,0.5",
        "--recipe",
        "paper",
        "--arch",
        "gru",
        "--features",
        "pose-trajectory",
    ];
    let o = beckon(&[&args[..], &["--epochs", "1", "--out", ckpt.to_str().unwrap()]].concat());
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let c = beckon_models::checkpoint::load(&ckpt).unwrap();
    assert_eq!(c.header.training["sessions"], 6, "three sessions from each copy, none merged");
    assert_eq!(c.header.training["datasets"], serde_json::json!(["fixtures", "fixtures-2"]));
    assert_eq!(c.header.features, beckon_features::FeatureSet::PoseTrajectory);
    // By default a small second dataset (a robot's one session) is repeated to half of the
    // windows; --natural-shares leaves it as it is.
    let robot = out.join("robot");
    let o = beckon(&["data", "convert", &fx, "--sessions", "20250730_170000", "--out", robot.to_str().unwrap()]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let windows_with = |extra: &[&str]| {
        let path = out.join("robot.bkn");
        let base = ["train", "--data", &fx, "--data", robot.to_str().unwrap(), "--recipe", "paper", "--arch", "gru", "--epochs", "1"];
        let o = beckon(&[&base[..], extra, &["--out", path.to_str().unwrap()]].concat());
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        let c = beckon_models::checkpoint::load(&path).unwrap();
        (c.header.training["train_windows"].as_u64().unwrap(), c.header.training["data_share"].clone())
    };
    let (natural, share) = windows_with(&["--natural-shares"]);
    assert_eq!(share, "natural");
    let (default, share) = windows_with(&[]);
    assert_eq!(share, serde_json::json!({"first": 0.5, "rest": 0.5}));
    assert!(default > natural, "the robot's windows repeated: {default} against {natural}");
    // Shares that do not match the datasets are refused.
    let o = beckon(&["train", "--data", &fx, "--data", &fx, "--data-share", "1", "--epochs", "1", "--out", ckpt.to_str().unwrap()]);
    assert!(!o.status.success() && String::from_utf8_lossy(&o.stderr).contains("--data-share gives 1 shares for 2 --data"));
    // Scored on both copies: every session under its own name.
    let scored = out.join("scored");
    let o = beckon(&["eval", "model", "--model", ckpt.to_str().unwrap(), "--data", &fx, "--data", &fx, "--out", scored.to_str().unwrap()]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let r = report(&scored);
    let (_, config) = r["configs"].as_object().unwrap().iter().next().unwrap();
    let mut tested: Vec<&str> = config["splits"][0]["test_sessions"].as_array().unwrap().iter().map(|v| v.as_str().unwrap()).collect();
    tested.sort();
    assert_eq!(tested[..2], ["fixtures-2/20250507_120000", "fixtures-2/20250723_093000"]);
    assert_eq!(tested.len(), 6);
    std::fs::remove_dir_all(out).unwrap();
}

#[test]
fn fine_tuning_refuses_another_model_and_zero_epochs_change_no_score() {
    let out = tmp("init");
    let (base, same) = (out.join("base.bkn"), out.join("same.bkn"));
    let fx = fixtures();
    let o = beckon(&[
        "train",
        "--data",
        &fx,
        "--arch",
        "gru",
        "--features",
        "pose",
        "--hidden",
        "12",
        "--stepping",
        "per-frame",
        "--epochs",
        "2",
        "--out",
        base.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    // Another backbone, size or feature set: one line naming both.
    for other in [&["--arch", "transformer"][..], &["--hidden", "16"], &["--features", "multimodal"]] {
        let args = [&["train", "--data", &fx, "--init", base.to_str().unwrap(), "--out", same.to_str().unwrap()][..], other].concat();
        let o = beckon(&args);
        let err = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(1), "{other:?}: {err}");
        assert!(err.contains("gru/pose hidden 12") && err.trim_end().lines().count() == 1, "{other:?}: {err}");
        assert!(!same.exists(), "nothing written");
    }
    assert!(String::from_utf8_lossy(&beckon(&["train", "--data", &fx, "--epochs", "0", "--out", same.to_str().unwrap()]).stderr)
        .contains("only when fine-tuning"));
    // Zero epochs from the checkpoint (its flags by default): the same scores, bit for bit.
    let o = beckon(&["train", "--data", &fx, "--init", base.to_str().unwrap(), "--epochs", "0", "--out", same.to_str().unwrap()]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let mut scores = Vec::new();
    for (m, name) in [(&base, "a"), (&same, "b")] {
        let dir = out.join(name);
        let o = beckon(&["eval", "model", "--model", m.to_str().unwrap(), "--data", &fx, "--out", dir.to_str().unwrap()]);
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        let r = report(&dir);
        assert_eq!(r["protocol"], "model");
        let c = r["configs"]["gru/pose"].clone();
        assert_eq!(c["trials"]["session_trials"].as_array().unwrap().len(), 3, "every session a trial");
        scores.push((c["frame_auroc"].clone(), c["frame_ece"].clone(), c["trials"].clone(), c["splits"][0]["frame"].clone()));
        for png in ["onset_aligned.png", "reliability_gru_pose.png"] {
            assert_eq!(&std::fs::read(dir.join(png)).unwrap()[1..4], b"PNG", "{png}");
        }
    }
    assert_eq!(scores[0], scores[1]);
    let tuned = beckon_models::checkpoint::load(&same).unwrap();
    assert_eq!(tuned.header.training["init"], base.to_str().unwrap());
    // The card says what the header holds, the fine-tuning included.
    let o = beckon(&["models", "card", same.to_str().unwrap(), "--json"]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let card: Json = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(card["model"], "gru hidden 12");
    assert_eq!(card["features"], "pose (51 values per frame, layout beckon-frame-v4)");
    assert_eq!(card["fine-tuned from"], base.to_str().unwrap());
    assert_eq!(card["epochs run"], "0");
    assert!(
        card["engagement rule"].as_str().unwrap().starts_with("p > 0.50 for 0.25 s of 0.54 s to engage, below 0.50 for 0.43 s"),
        "{card}"
    );
    let text = String::from_utf8(beckon(&["models", "card", base.to_str().unwrap()]).stdout).unwrap();
    assert!(text.contains("  optimiser: Adam lr 0.001, batch 64") && !text.contains("fine-tuned from"), "{text}");
    // The rule chosen again after fine-tuning, on the sessions the base held out for validation.
    let ruled = out.join("ruled.bkn");
    let o = beckon(&[
        "train",
        "--data",
        &fx,
        "--init",
        base.to_str().unwrap(),
        "--epochs",
        "1",
        "--rule-from",
        &fx,
        "--out",
        ruled.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let h = beckon_models::checkpoint::load(&ruled).unwrap().header;
    assert!(h.engagement.is_some() && h.training["rule_from"] == fx.as_str(), "{:?} {}", h.engagement, h.training);
    let card = String::from_utf8(beckon(&["models", "card", ruled.to_str().unwrap()]).stdout).unwrap();
    assert!(card.contains(&format!("  rule chosen on: {fx}")), "{card}");
    assert!(card.contains("  rule ranked by: trials") && !card.contains("labels led by"), "{card}");
    // A checkpoint that held nothing out has nothing to choose on: one line saying so.
    let paper = out.join("paper.bkn");
    assert!(beckon(&[
        "train",
        "--data",
        &fx,
        "--recipe",
        "paper",
        "--arch",
        "gru",
        "--features",
        "pose",
        "--hidden",
        "12",
        "--epochs",
        "1",
        "--out",
        paper.to_str().unwrap()
    ])
    .status
    .success());
    let o = beckon(&[
        "train",
        "--data",
        &fx,
        "--init",
        paper.to_str().unwrap(),
        "--epochs",
        "1",
        "--rule-from",
        &fx,
        "--out",
        ruled.to_str().unwrap(),
    ]);
    assert_eq!(o.status.code(), Some(1));
    assert!(String::from_utf8_lossy(&o.stderr).contains("lists no validation sessions"), "{}", String::from_utf8_lossy(&o.stderr));
    std::fs::remove_dir_all(out).unwrap();
}

/// One rule for paths: any bytes the system allows, on every flag, except video files, whose
/// names FFmpeg takes as UTF-8: those are refused in one line naming the flag, before any
/// output exists.
#[test]
fn paths_that_are_not_utf8_work_everywhere_but_for_ffmpeg() {
    use std::ffi::OsStr;
    use std::os::unix::ffi::OsStrExt;
    let out = tmp("non-utf8");
    let dir = out.join(OsStr::from_bytes(b"robot-\xff"));
    std::fs::create_dir_all(&dir).unwrap();
    let fx = Path::new(&fixtures()).join("feature_session_20250507_120000.npz");
    std::fs::copy(&fx, dir.join("feature_session_20250507_120000.npz")).unwrap();
    let run = |args: &[&OsStr]| Command::new(env!("CARGO_BIN_EXE_beckon")).args(args).output().unwrap();
    let s = OsStr::new;
    let model = dir.join("m.bkn");
    let o = run(&[
        s("train"),
        s("--data"),
        dir.as_os_str(),
        s("--recipe"),
        s("paper"),
        s("--arch"),
        s("gru"),
        s("--epochs"),
        s("1"),
        s("--out"),
        model.as_os_str(),
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let events = dir.join("events.jsonl");
    let replay = [
        s("replay"),
        s("--data"),
        dir.as_os_str(),
        s("--session"),
        s("20250507_120000"),
        s("--model"),
        model.as_os_str(),
        s("--events"),
        events.as_os_str(),
    ];
    let o = run(&replay);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert!(events.is_file(), "the events under a name that is not UTF-8");
    // A video under such a name: refused, naming the flag, and nothing else written.
    let (events2, video) = (dir.join("events2.jsonl"), dir.join("v.mp4"));
    let mut with_video = replay.to_vec();
    with_video[8] = events2.as_os_str();
    with_video.extend([s("--out-video"), video.as_os_str()]);
    let o = run(&with_video);
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(1), "{err}");
    assert!(err.contains("--out-video") && err.contains("not valid UTF-8"), "{err}");
    assert_eq!(err.trim().lines().count(), 1, "{err}");
    assert!(!events2.exists() && !video.exists());
    let _ = std::fs::remove_dir_all(&out);
}
