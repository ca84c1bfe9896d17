//! `beckon ros2 topics`: the image topics on a ROS 2 domain, without ROS's tools.

use std::time::Duration;

use anyhow::Result;
use clap::{Args, Subcommand};

#[derive(Debug, Subcommand)]
pub enum Ros2Command {
    /// List the image topics (sensor_msgs/Image, CompressedImage) whose publishers this machine
    /// can see on the domain, each with its type and every publisher's QoS — the names
    /// `run --source ros2:TOPIC` takes. Listens for --wait seconds of discovery first.
    Topics(TopicsArgs),
}

#[derive(Debug, Args)]
pub struct TopicsArgs {
    /// The DDS domain, 0-232 [default: $ROS_DOMAIN_ID, else 0].
    #[arg(long, value_parser = super::values::ros_domain_id)]
    pub ros_domain_id: Option<u16>,
    /// Seconds of discovery before the list is printed.
    #[arg(long, default_value = "2", value_parser = super::values::positive)]
    pub wait: f64,
    /// Print JSON (one array of {topic, type, publishers: [{reliable, transient_local}]}).
    #[arg(long)]
    pub json: bool,
}

pub fn run(cmd: Ros2Command) -> Result<()> {
    let Ros2Command::Topics(args) = cmd;
    let domain = super::values::domain_from_env(args.ros_domain_id)?;
    let participant = beckon_ros2::Participant::open(domain)?;
    std::thread::sleep(Duration::from_secs_f64(args.wait.min(600.0)));
    let topics = participant.image_topics();
    if args.json {
        let list: Vec<serde_json::Value> = topics
            .iter()
            .map(|t| {
                serde_json::json!({
                    "topic": t.name,
                    "type": t.kind.ros_name(),
                    "publishers": t.publishers.iter().map(|p| serde_json::json!({"reliable": p.reliable, "transient_local": p.transient_local})).collect::<Vec<_>>(),
                })
            })
            .collect();
        println!("{}", serde_json::to_string(&list)?);
        return Ok(());
    }
    if topics.is_empty() {
        eprintln!(
            "beckon: no image topic seen on domain {domain} in {:.1} s (is the camera driver on this domain, and multicast working?)",
            args.wait
        );
        return Ok(());
    }
    for t in &topics {
        let qos: Vec<String> = t.publishers.iter().map(ToString::to_string).collect();
        println!("{}\t{}\t{} publisher(s): {}", t.name, t.kind.ros_name(), t.publishers.len(), qos.join("; "));
    }
    Ok(())
}
