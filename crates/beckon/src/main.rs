//! `beckon`: does this person intend to interact with the robot?

mod commands;
mod progress;
mod signals;

use clap::{Parser, Subcommand};

/// Beckon tells a robot, frame by frame, whether a person seen by its camera intends to
/// interact with it (pose + facial emotion -> temporal model -> intent events).
#[derive(Debug, Parser)]
#[command(name = "beckon", version, about, long_about = None, propagate_version = true)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Debug, Subcommand)]
enum Command {
    /// Inspect, export and convert datasets (the MINT-RVAE release or Beckon's own format).
    #[command(subcommand)]
    Data(commands::data::DataCommand),
    /// Perceive one image: persons, keypoints, face boxes and emotions.
    Perceive(commands::perceive::PerceiveArgs),
    /// Perceive and track a video or a folder of frames and write a Beckon dataset.
    Extract(commands::perceive::ExtractArgs),
    /// Run the live pipeline on a video, a camera (/dev/videoN), a frame folder, a ROS 2 bag or
    /// a live ROS 2 image topic (ros2:TOPIC) and emit engage/disengage events (and, with
    /// --out-video, an annotated video; with --ros2, the ROS4HRI topics).
    ///
    /// Exit codes: 0 when the source ends normally, 1 on an error (bad source, model or frame;
    /// events written so far are flushed and kept), 2 on a wrong command line, 130 after
    /// SIGINT (Ctrl-C) and 143 after SIGTERM: the run ended cleanly at the next frame, every
    /// output complete (engaged tracks disengage). A second signal ends it at once. 3 when a
    /// video ended well before the frames its header declares (a warning says so; outputs are
    /// complete).
    Run(commands::run::RunArgs),
    /// Replay a recorded session (the release or a Beckon dataset) through the live runtime:
    /// each track's streaming probability, the engagement rule's events and the recording's
    /// labels, drawn on a canvas of the session's image size (--out-video, --serve). Exit codes
    /// as for `run`.
    Replay(commands::replay::ReplayArgs),
    /// The live pipeline on the sample video with the default model: events, per-frame
    /// records, a summary and the annotated video in results/demo/.
    Demo(commands::demo::DemoArgs),
    /// Label a Beckon dataset's sessions in the browser: a player of the recorded frames (or
    /// the boxes alone), each track's labels and suggestions on a timeline, marks by key, undo,
    /// and saves into the dataset (the replaced labels kept as numbered backups; a save from a
    /// page that read the session before another save is refused). Ctrl-C stops it.
    Label(commands::label::LabelArgs),
    /// Train a temporal intent model on a labelled dataset and write one checkpoint file.
    Train(commands::train::TrainArgs),
    /// Run the paper's evaluation protocols and write reports and plots.
    #[command(subcommand)]
    Eval(commands::eval::EvalCommand),
    /// MINT-RVAE: train the generative model, sample windows, score their realism.
    #[command(subcommand)]
    Rvae(commands::rvae::RvaeCommand),
    /// Perception models from registry packages (PyPI), converted to ONNX in Rust.
    #[command(subcommand)]
    Models(commands::models::ModelsCommand),
    /// Benchmarks: latency and throughput on this machine.
    #[command(subcommand)]
    Bench(commands::bench::BenchCommand),
    /// ROS 2 without ROS's tools: the image topics on a domain.
    #[command(subcommand)]
    Ros2(commands::ros2::Ros2Command),
    /// Whether this machine is ready, in a few seconds: models installed and verified (sha256),
    /// ONNX Runtime loads, FFmpeg and its H.264 encoder, cameras, the CPU's vector units, DDS,
    /// the live view's port; then a short speed test and the input size it recommends. One line
    /// per check with what to fix; exit code 1 when the main job cannot run.
    Doctor(commands::doctor::DoctorArgs),
}

/// An error and its causes on one line, each cause said once: a cause whose text a message
/// before it already holds (an error that prints its source, then the source itself) is not
/// repeated.
fn one_line(e: &anyhow::Error) -> String {
    let mut out = String::new();
    for cause in e.chain() {
        let text = cause.to_string();
        if out.is_empty() {
            out = text;
        } else if !out.contains(&text) {
            out.push_str(": ");
            out.push_str(&text);
        }
    }
    shorten(&out.replace('\n', " "))
}

/// An error line's longest run of text from the input (a path, an encoding string) is kept
/// to its first and last characters: a 10 MB path is not echoed whole.
fn shorten(line: &str) -> String {
    const KEEP: usize = 200;
    let words: Vec<String> = line
        .split(' ')
        .map(|w| {
            let n = w.chars().count();
            if n <= 2 * KEEP {
                return w.to_owned();
            }
            let head: String = w.chars().take(KEEP).collect();
            let tail: String = w.chars().skip(n - KEEP).collect();
            format!("{head}...({} characters left out)...{tail}", n - 2 * KEEP)
        })
        .collect();
    words.join(" ")
}

fn main() -> std::process::ExitCode {
    // Rust ignores SIGPIPE, which turns a closed stdout (`beckon perceive --json | head`) into a
    // panic in println!; the default action ends the process quietly, as other Unix tools do.
    // SAFETY: called once, before any thread starts; SIG_DFL is a valid handler for SIGPIPE.
    unsafe {
        libc::signal(libc::SIGPIPE, libc::SIG_DFL);
    }
    let cli = Cli::parse();
    let result = match cli.command {
        Command::Data(cmd) => commands::data::run(cmd),
        Command::Train(args) => commands::train::run(args),
        Command::Label(args) => commands::label::label(args),
        Command::Run(args) => commands::run::run(args),
        Command::Replay(args) => commands::replay::replay(args),
        Command::Demo(args) => commands::demo::demo(args),
        Command::Perceive(args) => commands::perceive::perceive(args),
        Command::Extract(args) => commands::perceive::extract(args),
        Command::Eval(cmd) => commands::eval::run(cmd),
        Command::Bench(cmd) => commands::bench::run(cmd),
        Command::Doctor(args) => commands::doctor::run(args),
        Command::Models(cmd) => commands::models::run(cmd),
        Command::Ros2(cmd) => commands::ros2::run(cmd),
        Command::Rvae(cmd) => commands::rvae::run(cmd),
    };
    match result {
        Ok(()) => match signals::stopped_by() {
            Some(signal) => std::process::ExitCode::from(128u8.saturating_add(signal)),
            None => std::process::ExitCode::SUCCESS,
        },
        Err(e) if e.is::<commands::EndedEarly>() => std::process::ExitCode::from(3),
        Err(e) if e.is::<commands::UsageError>() => {
            eprintln!("beckon: error: {}", one_line(&e));
            std::process::ExitCode::from(2)
        }
        Err(e) => {
            // One line: the context chain joined, naming the file, frame and field at fault.
            eprintln!("beckon: error: {}", one_line(&e));
            std::process::ExitCode::FAILURE
        }
    }
}

#[cfg(test)]
mod tests {
    use super::{one_line, shorten};

    /// An error that prints its source in its message, as many libraries' do.
    #[derive(Debug)]
    struct Says(std::io::Error);

    impl std::fmt::Display for Says {
        fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
            write!(f, "--serve 127.0.0.1:8080: {}", self.0)
        }
    }

    impl std::error::Error for Says {
        fn source(&self) -> Option<&(dyn std::error::Error + 'static)> {
            Some(&self.0)
        }
    }

    #[test]
    fn each_cause_is_said_once_on_one_line() {
        let io = std::io::Error::from(std::io::ErrorKind::AddrInUse);
        let cause = io.to_string();
        let line = one_line(&anyhow::Error::new(Says(io)));
        assert_eq!(line.matches(&cause).count(), 1, "{line}");
        let chained = anyhow::Error::new(std::io::Error::other("disk full")).context("writing x.json");
        assert_eq!(one_line(&chained), "writing x.json: disk full");
        assert_eq!(one_line(&anyhow::anyhow!("a\nb")), "a b");
    }

    #[test]
    fn a_huge_path_or_string_in_an_error_is_cut_in_its_middle() {
        let path = format!("/{}x.mp4", "a/".repeat(5_000_000));
        let line = one_line(&anyhow::anyhow!("{path}: no such file"));
        assert!(line.len() < 1_000, "{} bytes", line.len());
        assert!(line.starts_with("/a/a/") && line.ends_with("a/x.mp4: no such file") && line.contains("characters left out"), "{line}");
        assert_eq!(shorten("short words stay"), "short words stay");
    }
}
