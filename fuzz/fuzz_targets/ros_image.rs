//! Any bytes as a ROS 2 image message — `sensor_msgs/Image` (raw pixels in every encoding read)
//! or `CompressedImage` (JPEG, PNG), as a bag's record or a topic's sample carries it: decoding
//! must give an image or an error — never a panic (a 1-pixel-wide YUV image was one) or an
//! allocation the message does not back (a small PNG declaring 16384 x 16384 was one). The first
//! byte picks the type. Seeds: the messages of `crates/beckon/tests/bags/independent.py write`.
#![no_main]

use beckon_sources::bag::{decode, ImageKind};
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let Some((&kind, message)) = data.split_first() else { return };
    let kind = if kind & 1 == 0 { ImageKind::Raw } else { ImageKind::Compressed };
    let _ = decode(kind, message);
});
