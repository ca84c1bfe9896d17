//! Finding a labelled onset of intent: a person first labelled without intent, then with it.
//! `beckon demo` uses it to choose which recorded session to replay, by a rule stated here and
//! not by what a model does on it.

use beckon_core::Session;

/// One track's labelled change from "no intent" to "intent".
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Onset {
    /// Index of the session in the list searched.
    pub session: usize,
    /// The track.
    pub track: u32,
    /// The first frame labelled with intent.
    pub frame: u32,
    /// Consecutive observations of the track labelled without intent just before.
    pub lead: usize,
    /// Consecutive observations labelled with intent from `frame` on.
    pub intent: usize,
}

/// The clearest onset in `sessions`: of every change from at least `min_lead` observations of a
/// track labelled without intent to observations labelled with intent, the one with the longest
/// run of intent; ties go to the longer lead, then to the earlier session. Unlabelled
/// observations break a run. `None` when no track has such a change.
pub fn clearest_onset(sessions: &[Session], min_lead: usize) -> Option<Onset> {
    let mut best: Option<Onset> = None;
    for (s, session) in sessions.iter().enumerate() {
        for track in session.tracks() {
            let labels: Vec<Option<bool>> = track.observations.iter().map(|(_, o)| o.label).collect();
            for i in 1..labels.len() {
                if !(labels[i - 1] == Some(false) && labels[i] == Some(true)) {
                    continue;
                }
                let lead = labels[..i].iter().rev().take_while(|l| **l == Some(false)).count();
                let intent = labels[i..].iter().take_while(|l| **l == Some(true)).count();
                if lead < min_lead {
                    continue;
                }
                let better = best.as_ref().is_none_or(|b| (intent, lead) > (b.intent, b.lead));
                if better {
                    best = Some(Onset { session: s, track: track.id, frame: track.observations[i].0, lead, intent });
                }
            }
        }
    }
    best
}

#[cfg(test)]
mod tests {
    use super::*;
    use beckon_core::{Frame, Observation, SessionMeta, KEYPOINTS};

    /// One track (id 1) with these labels on consecutive frames.
    fn session(labels: &[Option<bool>]) -> Session {
        let frames = labels
            .iter()
            .enumerate()
            .map(|(f, &label)| Frame {
                frame: f as u32,
                time_s: None,
                persons: vec![Observation {
                    track: Some(1),
                    box_in_image: [0.0, 0.0, 10.0, 10.0],
                    score: None,
                    keypoints_in_image: [[0.0; 3]; KEYPOINTS],
                    emotion: None,
                    label,
                }],
            })
            .collect();
        Session {
            meta: SessionMeta { id: "s".into(), scene: None, recorded: None, source: "t".into(), image_size: None, fps: None },
            frames,
        }
    }

    #[test]
    fn the_longest_intent_after_a_long_enough_lead_wins() {
        let (f, t, n) = (Some(false), Some(true), None);
        let a = session(&[f, f, t, t, t, t, t, f]); // lead 2: too short for min_lead 3
        let b = session(&[f, f, f, t, t, f, f, f, f, t, t, t]); // leads 3 and 4; runs 2 and 3
        let c = session(&[f, f, f, n, t, t, t, t]); // the unlabelled frame breaks the change
        let onset = clearest_onset(&[a.clone(), b, c], 3).unwrap();
        assert_eq!(onset, Onset { session: 1, track: 1, frame: 9, lead: 4, intent: 3 });
        assert_eq!(clearest_onset(std::slice::from_ref(&a), 2).map(|o| (o.frame, o.intent)), Some((2, 5)));
        assert_eq!(clearest_onset(&[a], 3), None);
        assert_eq!(clearest_onset(&[], 0), None);
    }
}
