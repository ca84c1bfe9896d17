//! `beckon doctor`: whether this machine is ready, one line per check with what to fix, then a
//! short speed test and the input size it recommends. Exit code 1 when something the main job
//! needs (models, ONNX Runtime, FFmpeg) is missing.

use std::path::PathBuf;

use anyhow::Result;
use beckon_core::models_dir::ModelsDir;
use beckon_install::FileCheck;
use clap::Args;

#[derive(Debug, Args)]
pub struct DoctorArgs {
    /// Models folder [default: $BECKON_MODELS, else ~/.cache/beckon/models].
    #[arg(long)]
    pub models: Option<PathBuf>,
    /// libonnxruntime.so [default: $BECKON_ORT_LIB, else the models folder's].
    #[arg(long)]
    pub ort_lib: Option<PathBuf>,
    /// The live view's port to check.
    #[arg(long, default_value_t = 8080)]
    pub port: u16,
    /// Skip the speed test (about 3 s).
    #[arg(long)]
    pub no_bench: bool,
    /// Skip the DDS check (it starts a participant, which talks on the network's interfaces).
    #[arg(long)]
    pub no_dds: bool,
}

/// How a check came out.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Status {
    Ok,
    /// Works, or is optional, but worth knowing.
    Warn,
    /// The main job cannot run.
    Fail,
}

struct Check {
    status: Status,
    what: &'static str,
    detail: String,
    fix: Option<String>,
}

impl Check {
    fn print(&self) {
        let tag = match self.status {
            Status::Ok => "ok  ",
            Status::Warn => "warn",
            Status::Fail => "FAIL",
        };
        match &self.fix {
            Some(fix) => println!("{tag}  {}: {} — fix: {fix}", self.what, self.detail),
            None => println!("{tag}  {}: {}", self.what, self.detail),
        }
    }
}

fn models_check(models: &ModelsDir) -> Check {
    let dir = models.root().display().to_string();
    let fix = Some("beckon models install".to_owned());
    match beckon_install::verify(models.root()) {
        Err(why) => Check { status: Status::Fail, what: "models", detail: format!("not installed in {dir} ({why})"), fix },
        Ok(files) => {
            let bad: Vec<String> = files
                .iter()
                .filter(|(_, c)| *c != FileCheck::Ok)
                .map(|(name, c)| {
                    let why = match c {
                        FileCheck::Missing => "missing",
                        FileCheck::Changed => "changed since it was installed (sha256 differs)",
                        FileCheck::Unrecorded | FileCheck::Ok => "not in the manifest",
                    };
                    format!("{name} {why}")
                })
                .collect();
            if bad.is_empty() {
                Check { status: Status::Ok, what: "models", detail: format!("{} files verified (sha256) in {dir}", files.len()), fix: None }
            } else {
                Check { status: Status::Fail, what: "models", detail: format!("{dir}: {}", bad.join("; ")), fix }
            }
        }
    }
}

fn ort_check(library: &std::path::Path) -> Check {
    match beckon_perception::check_ort(library) {
        Ok(()) => Check { status: Status::Ok, what: "ONNX Runtime", detail: format!("loads from {}", library.display()), fix: None },
        Err(e) => Check {
            status: Status::Fail,
            what: "ONNX Runtime",
            detail: e.to_string(),
            fix: Some(
                "beckon models install (puts libonnxruntime.so from the onnxruntime wheel into the models folder), or --ort-lib / \
                 BECKON_ORT_LIB naming one; `--engine tract` (a build with `--features tract`) runs without it, ~5x slower"
                    .into(),
            ),
        },
    }
}

fn ffmpeg_checks() -> Vec<Check> {
    match beckon_sources::ffmpeg_facts() {
        Err(e) => vec![Check {
            status: Status::Fail,
            what: "FFmpeg",
            detail: e.to_string(),
            fix: Some("bash scripts/setup.sh (Debian's libav*-dev)".into()),
        }],
        Ok(f) => {
            let encoder = match f.video_encoder {
                Some("libx264") => {
                    Check { status: Status::Ok, what: "video encoder", detail: "H.264 (libx264) for --out-video".into(), fix: None }
                }
                Some(other) => Check {
                    status: Status::Warn,
                    what: "video encoder",
                    detail: format!("no libx264: --out-video writes {other}"),
                    fix: Some("a FFmpeg built with libx264 (Debian's libavcodec has it)".into()),
                },
                None => Check {
                    status: Status::Warn,
                    what: "video encoder",
                    detail: "none: --out-video and --record-video cannot work".into(),
                    fix: Some("Debian's libavcodec".into()),
                },
            };
            let version = Check { status: Status::Ok, what: "FFmpeg", detail: format!("libavcodec {}", f.libavcodec), fix: None };
            let v4l2 = if f.v4l2 {
                None
            } else {
                Some(Check {
                    status: Status::Warn,
                    what: "camera input",
                    detail: "this FFmpeg has no video4linux2 device: cameras cannot be read".into(),
                    fix: Some("Debian's libavdevice".into()),
                })
            };
            [Some(version), Some(encoder), v4l2].into_iter().flatten().collect()
        }
    }
}

fn camera_checks() -> Vec<Check> {
    let mut devices: Vec<PathBuf> = std::fs::read_dir("/dev")
        .into_iter()
        .flatten()
        .flatten()
        .map(|e| e.path())
        .filter(|p| {
            p.file_name().and_then(|n| n.to_str()).is_some_and(|n| n.starts_with("video") && n[5..].chars().all(|c| c.is_ascii_digit()))
        })
        .collect();
    devices.sort();
    if devices.is_empty() {
        return vec![Check {
            status: Status::Warn,
            what: "cameras",
            detail: "no /dev/video* device (a video file or a folder of frames works as --source)".into(),
            fix: None,
        }];
    }
    devices
        .iter()
        .map(|d| match beckon_sources::Source::open(d) {
            Ok(s) => Check {
                status: Status::Ok,
                what: "camera",
                detail: format!("{} opens{}", d.display(), s.fps().map(|f| format!(", {f:.0} fps")).unwrap_or_default()),
                fix: None,
            },
            Err(e) => Check { status: Status::Warn, what: "camera", detail: e.to_string(), fix: None },
        })
        .collect()
}

fn cpu_check() -> Check {
    let mut have: Vec<&str> = Vec::new();
    #[cfg(target_arch = "x86_64")]
    {
        for (name, on) in [
            ("sse4.2", std::arch::is_x86_feature_detected!("sse4.2")),
            ("avx2", std::arch::is_x86_feature_detected!("avx2")),
            ("fma", std::arch::is_x86_feature_detected!("fma")),
            ("avx512f", std::arch::is_x86_feature_detected!("avx512f")),
            ("avx512vnni", std::arch::is_x86_feature_detected!("avx512vnni")),
        ] {
            if on {
                have.push(name);
            }
        }
    }
    #[cfg(target_arch = "aarch64")]
    {
        for (name, on) in [
            ("neon", std::arch::is_aarch64_feature_detected!("neon")),
            ("dotprod", std::arch::is_aarch64_feature_detected!("dotprod")),
            ("fp16", std::arch::is_aarch64_feature_detected!("fp16")),
        ] {
            if on {
                have.push(name);
            }
        }
    }
    let cores = super::values::cores();
    let wide = have.iter().any(|h| ["avx2", "neon"].contains(h));
    Check {
        status: if wide { Status::Ok } else { Status::Warn },
        what: "CPU",
        detail: format!(
            "{} with {cores} core(s) for this process; vector units: {}",
            std::env::consts::ARCH,
            if have.is_empty() { "none found".into() } else { have.join(", ") }
        ),
        fix: (!wide).then(|| "expect slow perception: try --size 320 or --perceive-every 2".into()),
    }
}

fn dds_check() -> Check {
    let domain = std::env::var("ROS_DOMAIN_ID").ok().and_then(|v| v.trim().parse::<u16>().ok()).unwrap_or(0);
    let config = beckon_ros2::Ros2Config { namespace: "/".into(), node_name: "beckon_doctor".into(), frame_id: None };
    let started = beckon_ros2::Participant::open(domain).and_then(|p| beckon_ros2::Ros2Sink::start(&config, &p).map(|s| (p, s)));
    match started {
        Ok((participant, sink)) => {
            drop(sink);
            // A moment of discovery, so that a camera driver's topic can be named.
            std::thread::sleep(std::time::Duration::from_millis(1500));
            let cameras: Vec<String> = participant.image_topics().into_iter().map(|t| t.name).collect();
            let seen = if cameras.is_empty() {
                "no image topic seen".to_owned()
            } else {
                format!("image topics: {} (`--source ros2:TOPIC`)", cameras.join(", "))
            };
            Check {
                status: Status::Ok,
                what: "ROS 2 (DDS)",
                detail: format!("a participant starts on domain {domain} (--ros2 works); {seen}"),
                fix: None,
            }
        }
        Err(e) => Check {
            status: Status::Warn,
            what: "ROS 2 (DDS)",
            detail: format!("domain {domain}: {e}"),
            fix: Some("check ROS_DOMAIN_ID and that multicast works on a network interface".into()),
        },
    }
}

fn port_check(port: u16) -> Check {
    match std::net::TcpListener::bind(("127.0.0.1", port)) {
        Ok(_) => Check { status: Status::Ok, what: "live view", detail: format!("port {port} is free (--serve)"), fix: None },
        Err(e) => Check {
            status: Status::Warn,
            what: "live view",
            detail: format!("127.0.0.1:{port}: {e}"),
            fix: Some(format!("--serve 127.0.0.1:PORT with another port, or 127.0.0.1:0 for any (not {port})")),
        },
    }
}

/// A few perceptions at each size on a synthetic frame, one worker per core (up to two): the
/// frames per second `run` can expect for pose on a 640 x 480 camera, and the size for 20.
fn bench_checks(models: &ModelsDir, library: &std::path::Path) -> Result<Vec<Check>> {
    use beckon_perception::{Engine, Looking, Perceiver, PerceptionConfig, YoloShape, YoloSize};
    let workers = super::values::cores().min(2);
    // A textured frame: YOLO's cost does not depend on what is in it; people add face and
    // emotion, ~3-5 ms each (docs/speed.md).
    let image = image::RgbImage::from_fn(640, 480, |x, y| image::Rgb([(x % 251) as u8, (y % 241) as u8, ((x + y) % 239) as u8]));
    let mut rates = Vec::new();
    for size in [YoloSize::S320, YoloSize::S480, YoloSize::S640] {
        let config = PerceptionConfig {
            engine: Engine::Ort { library: library.to_owned() },
            models: models.root().to_owned(),
            size,
            shape: YoloShape::Square,
            threads: 1,
            score_threshold: 0.25,
            refine_faces: false,
            looking: Looking::WholeFrames,
            perceive_every: 1,
            tiles: None,
        };
        let mut p = Perceiver::new(config)?;
        let r = beckon_runtime::bench::bench_perceive(&mut p, &image, 8)?;
        let ms = r.stages_ms.total.median.unwrap_or(f64::NAN);
        rates.push((size.pixels(), workers as f64 * 1000.0 / ms, ms));
    }
    let line = rates.iter().map(|(s, fps, ms)| format!("{s}: {ms:.0} ms a frame, ~{fps:.0} fps")).collect::<Vec<_>>().join("; ");
    let best = rates.iter().rev().find(|(_, fps, _)| *fps >= 20.0);
    let mut out = vec![Check { status: Status::Ok, what: "speed", detail: format!("pose with {workers} worker(s): {line}"), fix: None }];
    out.push(match best {
        Some((s, fps, _)) => Check {
            status: Status::Ok,
            what: "recommended",
            detail: format!(
                "--size {s} for >= 20 fps here (~{fps:.0} fps; nobody is in the test frame, and each person adds face and emotion)"
            ),
            fix: None,
        },
        None => Check {
            status: Status::Warn,
            what: "recommended",
            detail: "no size reaches 20 fps here".into(),
            fix: Some("--size 320 --perceive-every 2 (perceive every other frame; docs/perception.md)".into()),
        },
    });
    Ok(out)
}

pub fn run(args: DoctorArgs) -> Result<()> {
    let models = args.models.clone().map_or_else(ModelsDir::default_location, ModelsDir::at);
    let library = args.ort_lib.clone().unwrap_or_else(|| models.ort_library());
    let mut checks = vec![models_check(&models), ort_check(&library)];
    checks.extend(ffmpeg_checks());
    checks.extend(camera_checks());
    checks.push(cpu_check());
    if !args.no_dds {
        checks.push(dds_check());
    }
    checks.push(port_check(args.port));
    for c in &checks {
        c.print();
    }
    let ready = !checks.iter().any(|c| c.status == Status::Fail);
    if ready && !args.no_bench {
        match bench_checks(&models, &library) {
            Ok(b) => b.iter().for_each(Check::print),
            Err(e) => Check { status: Status::Warn, what: "speed", detail: format!("{e:#}"), fix: None }.print(),
        }
    }
    if ready {
        // The camera the check found, else a file: never a camera just said not to be there.
        let camera = (0..10).map(|k| format!("/dev/video{k}")).find(|p| std::path::Path::new(p).exists());
        match camera {
            Some(cam) => println!("ready: `beckon run --source {cam} --model models/default.bkn --serve`"),
            None => println!("ready: `beckon run --source VIDEO_FILE --model models/default.bkn --serve` (no camera here; a video file, image folder or ROS 2 bag as --source)"),
        }
        Ok(())
    } else {
        Err(super::NotReady.into())
    }
}
