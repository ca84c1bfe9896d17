//! Several datasets as one: a robot's few sessions beside the release's many.

use beckon_core::Session;

/// The name a dataset folder gives its sessions when datasets are combined: its last path
/// component (`../shared/data/mint-rvae/Env1_2` -> `Env1_2`), `data` when it has none.
pub fn dataset_name(dir: &std::path::Path) -> String {
    dir.file_name().map_or_else(|| "data".to_owned(), |n| n.to_string_lossy().into_owned())
}

/// Puts datasets side by side. One dataset comes back as it is. Several: every session id
/// becomes `NAME/ID` and every scene `NAME/SCENE` (`NAME` when the session has none), so no two
/// datasets' sessions collide and each keeps its own scenes; two datasets of one name are told
/// apart as `NAME`, `NAME-2`, ... in the order given. Returns the sessions and each dataset's
/// name, in order.
pub fn combine(datasets: Vec<(String, Vec<Session>)>) -> (Vec<Session>, Vec<String>) {
    if datasets.len() == 1 {
        let (names, sessions): (Vec<String>, Vec<Vec<Session>>) = datasets.into_iter().unzip();
        return (sessions.into_iter().flatten().collect(), names);
    }
    let mut names: Vec<String> = Vec::with_capacity(datasets.len());
    let mut out = Vec::new();
    for (name, sessions) in datasets {
        let mut unique = name.clone();
        let mut n = 1;
        while names.contains(&unique) {
            n += 1;
            unique = format!("{name}-{n}");
        }
        for mut s in sessions {
            s.meta.id = format!("{unique}/{}", s.meta.id);
            s.meta.scene = Some(match &s.meta.scene {
                Some(scene) => format!("{unique}/{scene}"),
                None => unique.clone(),
            });
            out.push(s);
        }
        names.push(unique);
    }
    (out, names)
}

/// The sessions of `sessions` from dataset `name` as [`combine`] named them (all of them when
/// only one dataset was combined).
pub fn of_dataset<'a>(sessions: &'a [Session], name: &str, combined: usize) -> Vec<&'a Session> {
    let prefix = format!("{name}/");
    sessions.iter().filter(|s| combined == 1 || s.meta.id.starts_with(&prefix)).collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use beckon_core::SessionMeta;

    fn session(id: &str, scene: Option<&str>) -> Session {
        let meta =
            SessionMeta { id: id.into(), scene: scene.map(str::to_owned), recorded: None, source: "t".into(), image_size: None, fps: None };
        Session { meta, frames: Vec::new() }
    }

    #[test]
    fn colliding_ids_and_names_are_kept_apart() {
        let (one, names) = combine(vec![("a".into(), vec![session("s1", Some("env1"))])]);
        assert_eq!((one[0].meta.id.as_str(), one[0].meta.scene.as_deref(), names), ("s1", Some("env1"), vec!["a".to_owned()]));
        let (all, names) = combine(vec![
            ("robot".into(), vec![session("s1", Some("env1")), session("s2", None)]),
            ("robot".into(), vec![session("s1", Some("env1"))]),
        ]);
        let ids: Vec<(&str, &str)> = all.iter().map(|s| (s.meta.id.as_str(), s.meta.scene.as_deref().unwrap_or(""))).collect();
        assert_eq!(ids, [("robot/s1", "robot/env1"), ("robot/s2", "robot"), ("robot-2/s1", "robot-2/env1")]);
        assert_eq!(names, ["robot", "robot-2"]);
        assert_eq!(of_dataset(&all, "robot", 2).len(), 2);
        assert_eq!(dataset_name(std::path::Path::new("../shared/data/mint-rvae/Env1_2")), "Env1_2");
    }
}
