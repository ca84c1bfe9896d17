//! A recorded session played back as a source (`beckon replay`): every frame is a plain canvas
//! of the session's image size carrying the session's tracked observations, so that everything
//! after perception (features, streaming model, engagement rule, overlay, sinks) is the live code.

use beckon_core::Session;
use image::{Rgb, RgbImage};

use crate::SourceFrame;

/// The canvas colour: dark, so the overlay's grey, yellow and green stand out.
pub const CANVAS: Rgb<u8> = Rgb([28, 28, 32]);

/// Image size when a session does not say (the release's camera: 640 x 480).
pub const DEFAULT_IMAGE_SIZE: [u32; 2] = [640, 480];

/// A session's frames in order, each with its observations (track ids as recorded).
#[derive(Debug)]
pub struct Recorded {
    session: Session,
    next: usize,
    fps: f64,
    size: [u32; 2],
}

impl Recorded {
    /// Plays `session`; frames without a time are placed at `frame / fps` (the session's own
    /// rate wins when it has one).
    pub fn new(session: Session, fps: f64) -> Self {
        let fps = session.meta.fps.filter(|f| f.is_finite() && *f > 0.0).unwrap_or(fps);
        let size = session.meta.image_size.filter(|[w, h]| *w > 0 && *h > 0).unwrap_or(DEFAULT_IMAGE_SIZE);
        Self { session, next: 0, fps, size }
    }

    /// The session's id.
    pub fn id(&self) -> &str {
        &self.session.meta.id
    }

    /// Frames per second of playback.
    pub fn fps(&self) -> f64 {
        self.fps
    }

    /// Frames in the session.
    pub fn len(&self) -> usize {
        self.session.frames.len()
    }

    /// Whether the session has no frames.
    pub fn is_empty(&self) -> bool {
        self.session.frames.is_empty()
    }

    pub(crate) fn next_frame(&mut self) -> Option<SourceFrame> {
        let f = self.session.frames.get_mut(self.next)?;
        self.next += 1;
        Some(SourceFrame {
            index: f.frame as usize,
            time_s: f.time_s.unwrap_or(f64::from(f.frame) / self.fps),
            image: RgbImage::from_pixel(self.size[0], self.size[1], CANVAS),
            // Each frame is played once: its people move to the loop rather than being copied.
            observations: Some(std::mem::take(&mut f.persons)),
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use beckon_core::{Frame, Observation, SessionMeta, KEYPOINTS};

    fn session(fps: Option<f64>) -> Session {
        let person = Observation {
            track: Some(4),
            box_in_image: [1.0, 2.0, 3.0, 4.0],
            score: None,
            keypoints_in_image: [[0.0; 3]; KEYPOINTS],
            emotion: None,
            label: Some(true),
        };
        Session {
            meta: SessionMeta { id: "s".into(), scene: None, recorded: None, source: "test".into(), image_size: Some([320, 240]), fps },
            frames: vec![
                Frame { frame: 0, time_s: None, persons: vec![] },
                Frame { frame: 3, time_s: None, persons: vec![person.clone()] },
                Frame { frame: 4, time_s: Some(9.0), persons: vec![person] },
            ],
        }
    }

    #[test]
    fn frames_keep_their_numbers_observations_and_times() {
        let mut r = crate::Source::Recorded(Recorded::new(session(None), 10.0));
        assert_eq!(r.fps(), Some(10.0));
        assert_eq!(r.len_hint(), Some(3));
        let f0 = r.next_frame().unwrap().unwrap();
        assert_eq!((f0.index, f0.time_s, f0.image.dimensions()), (0, 0.0, (320, 240)));
        assert_eq!(f0.observations, Some(vec![]));
        assert_eq!(*f0.image.get_pixel(5, 5), CANVAS);
        let f1 = r.next_frame().unwrap().unwrap();
        assert_eq!((f1.index, f1.time_s), (3, 0.3));
        assert_eq!(f1.observations.as_ref().map(|o| o[0].track), Some(Some(4)));
        assert_eq!(r.next_frame().unwrap().unwrap().time_s, 9.0, "a recorded time wins");
        assert!(r.next_frame().unwrap().is_none());
        // The session's own rate wins over the fallback.
        assert_eq!(Recorded::new(session(Some(25.0)), 10.0).fps(), 25.0);
    }
}
