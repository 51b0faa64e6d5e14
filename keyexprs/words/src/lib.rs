//! What homeseek's answers say to people, in one place below every node and
//! the command line, so that the store's, the search's and the notices'
//! words read alike: a stamp as a UTC date, an age ("3 minutes ago"), a
//! time given on the command line as UNIX nanoseconds or as an age
//! (`--after 30m`), counted nouns ("1 look", "21 looks"), a location, a
//! notice, an edge's report and an edge's status.

pub mod json;
pub mod vocabulary;

use homeseek_keyexprs::agents::{AgentCaps, Notice};
use homeseek_keyexprs::edge::EdgeStatus;
use homeseek_keyexprs::{EventKind, Location, ObjectEvent};

use thiserror::Error;

/// A time flag that is neither UNIX nanoseconds nor an age.
#[derive(Debug, Clone, PartialEq, Eq, Error)]
#[error("{flag} {text}: {why}")]
pub struct TimeError {
    /// The flag (`--after`).
    pub flag: String,
    /// What was given.
    pub text: String,
    /// What is wrong, and what to give.
    pub why: &'static str,
}

/// Parses a time given as UNIX nanoseconds, or as an age such as `90s`,
/// `30m`, `2h`, `3d` (that long before now; jiff's friendly durations, so
/// `1.5h` and `1h30m` too, a day being 24 hours).
pub fn parse_time(flag: &str, text: &str, now_ns: u64) -> Result<u64, TimeError> {
    if !text.is_empty() && text.bytes().all(|b| b.is_ascii_digit()) {
        return text.parse().map_err(|_| TimeError {
            flag: flag.to_owned(),
            text: text.to_owned(),
            why: "does not fit in u64 nanoseconds",
        });
    }
    let age = span(
        flag,
        text,
        "give UNIX nanoseconds or an age like 90s, 30m, 2h, 3d",
    )?;
    let age_ns = u64::try_from(age.as_nanos()).unwrap_or(u64::MAX);
    Ok(now_ns.saturating_sub(age_ns))
}

/// A length of time given as a flag (`90s`, `30m`, `2h`, `3d`), positive.
pub fn parse_span(flag: &str, text: &str) -> Result<std::time::Duration, TimeError> {
    let d = span(flag, text, "give a length of time like 90s, 30m, 2h, 3d")?;
    if d.is_zero() {
        return Err(TimeError {
            flag: flag.to_owned(),
            text: text.to_owned(),
            why: "the length must be more than 0",
        });
    }
    Ok(d)
}

fn span(flag: &str, text: &str, hint: &'static str) -> Result<std::time::Duration, TimeError> {
    let fail = |why| TimeError {
        flag: flag.to_owned(),
        text: text.to_owned(),
        why,
    };
    let d = text
        .parse::<jiff::Span>()
        .ok()
        .and_then(|s| {
            s.to_duration(jiff::SpanRelativeTo::days_are_24_hours())
                .ok()
        })
        .ok_or_else(|| fail(hint))?;
    if d.is_negative() {
        return Err(fail("the age must be positive"));
    }
    std::time::Duration::try_from(d).map_err(|_| fail(hint))
}

/// `2026-12-14 11:30:05 UTC`
pub fn utc(stamp_ns: u64) -> String {
    match jiff::Timestamp::from_nanosecond(i128::from(stamp_ns)) {
        Ok(t) => t.strftime("%Y-%m-%d %H:%M:%S UTC").to_string(),
        // Past jiff's year 9999: said as it is.
        Err(_) => format!("{stamp_ns} ns after 1970"),
    }
}

/// `3 minutes ago`: whole seconds below a minute, minutes below an hour,
/// hours below two days, then days.
pub fn ago(stamp_ns: u64, now_ns: u64) -> String {
    if stamp_ns > now_ns {
        return "in the future (clock skew)".into();
    }
    let s = (now_ns - stamp_ns) / 1_000_000_000;
    match s {
        0 => "just now".into(),
        1..=59 => format!("{} ago", counted(s, "second")),
        60..=3599 => format!("{} ago", counted(s / 60, "minute")),
        3600..=172_799 => format!("{} ago", counted(s / 3600, "hour")),
        _ => format!("{} ago", counted(s / 86_400, "day")),
    }
}

/// `1 look`, `21 looks`: a count and its noun (English plural in `s`).
pub fn counted(n: u64, noun: &str) -> String {
    if n == 1 {
        format!("1 {noun}")
    } else {
        format!("{n} {noun}s")
    }
}

/// `a`, `a and b`, `a, b and c`.
pub fn listed(items: &[String]) -> String {
    match items {
        [] => String::new(),
        [one] => one.clone(),
        [init @ .., last] => format!("{} and {last}", init.join(", ")),
    }
}

/// A location as `get` and `find` say it: where (in words when the store
/// has the home's map, else in metres), how long ago and when, what
/// happened to it since, and who saw it. Ids and stamps are left to
/// `--json`.
pub fn describe_location(loc: &Location, now: u64) -> String {
    let place = match (&loc.place, loc.position_m) {
        (Some(words), _) => words.clone(),
        (None, Some([x, y, z])) => format!("at ({x:.2}, {y:.2}, {z:.2}) m"),
        (None, None) => "at an unknown place".to_owned(),
    };
    let mut nodes: Vec<String> = Vec::new();
    for s in &loc.sightings {
        let n = s.node.to_string();
        if !nodes.contains(&n) {
            nodes.push(n);
        }
    }
    let mut flags = Vec::new();
    if loc.kind == EventKind::Taken {
        flags.push("TAKEN AWAY".to_owned());
    }
    if let Some(r) = loc.retired_ns {
        flags.push(format!("taken away {}", ago(r, now)));
    }
    if loc.invalid {
        flags.push("marked invalid".to_owned());
    }
    if loc.confirmed {
        flags.push("confirmed".to_owned());
    }
    let flags = if flags.is_empty() {
        String::new()
    } else {
        format!(" [{}]", flags.join(", "))
    };
    let others: Vec<&str> = loc
        .tags
        .iter()
        .filter(|t| **t != loc.tag)
        .map(|t| t.as_str())
        .collect();
    let also = if others.is_empty() {
        String::new()
    } else {
        format!("; also tagged {}", others.join(", "))
    };
    let (how, named) = match loc.source {
        homeseek_keyexprs::Source::Tracking => ("seen by", ""),
        homeseek_keyexprs::Source::Search => ("found by", ""),
        homeseek_keyexprs::Source::Cloud => ("seen by", " (named by the cloud)"),
    };
    let since = match &loc.taken_since {
        Some(t) => format!("\n    {}", taken_since_line(t, now)),
        None => String::new(),
    };
    format!(
        "{tag}: {place}, {ago} ({when}){flags}\n    {how} {nodes}{named}{also}{since}",
        tag = loc.tag,
        ago = ago(loc.stamp_ns, now),
        when = utc(loc.stamp_ns),
        nodes = if nodes.is_empty() {
            "nobody".into()
        } else {
            listed(&nodes)
        },
    )
}

/// What happened since an old answer: "but cam-desk-a saw it taken away
/// from on top of the desk-1 2 hours ago, so it may not be there now".
pub fn taken_since_line(t: &homeseek_keyexprs::TakenSince, now: u64) -> String {
    let who: Vec<String> = t.nodes.iter().map(|n| n.to_string()).collect();
    let who = if who.is_empty() {
        "a sensor".to_owned()
    } else {
        listed(&who)
    };
    let from = match &t.place {
        Some(p) => format!(" from {p}"),
        None => String::new(),
    };
    format!(
        "but {who} saw it taken away{from} {}, so it may not be there now",
        ago(t.stamp_ns, now)
    )
}

/// One line about a search agent for `homeseek nodes`: its kind, sensors,
/// map, whether it searches, and what it learned of its team.
pub fn agent_caps_line(c: &AgentCaps) -> String {
    let learned = match &c.learned {
        None => String::new(),
        Some(l) => match &l.refused {
            Some(why) => format!("; learned limits not used: {why}"),
            None => {
                let names = |v: &[homeseek_keyexprs::Id]| {
                    if v.is_empty() {
                        "nobody".to_string()
                    } else {
                        listed(&v.iter().map(|i| i.to_string()).collect::<Vec<_>>())
                    }
                };
                let searches = if l.searches == 1 {
                    "1 search".to_string()
                } else {
                    format!("{} searches", l.searches)
                };
                format!(
                    "; learned from {searches} where {} look and where {} missed",
                    names(&l.reach_of),
                    names(&l.misses_of)
                )
            }
        },
    };
    format!(
        "{:<10} {} ({}, {}, map {}, {}{learned})",
        "agent",
        c.agent,
        c.kind.as_str(),
        c.sensors.join("+"),
        c.map,
        if c.busy { "searching" } else { "idle" }
    )
}

/// The gateway's view of the cloud (`store/stats`' `cloud`), for `homeseek
/// nodes`: reachability, round trip, workers, counts, then the newest
/// decisions one per line with how long ago.
pub fn cloud_status_lines(c: &homeseek_keyexprs::cloud::CloudStatus, now_ns: u64) -> String {
    let reach = match (c.reachable, c.rtt_ms) {
        (true, Some(r)) => format!("reachable, round trip {r} ms"),
        (false, Some(r)) => format!("UNREACHABLE (last round trip {r} ms)"),
        (_, None) => "not reached yet".to_string(),
    };
    let workers: Vec<String> = c.workers.iter().map(|w| w.to_string()).collect();
    let workers = match workers.len() {
        0 => "no worker".to_string(),
        1 => format!("1 worker ({})", workers[0]),
        n => format!("{n} workers ({})", listed(&workers)),
    };
    let mut out = format!(
        "{:<10} {reach}, {workers}; {} crops sent, {} kept local, {} named by the cloud; {} requests left in the budget",
        "cloud", c.sent, c.kept_local, c.named, c.budget_left
    );
    if c.samples_waiting > 0 {
        out.push_str(&format!(
            "; {} labelled samples waiting to go up",
            c.samples_waiting
        ));
    }
    for d in &c.recent {
        out.push_str(&format!(
            "\n           {}/{} {}: {}",
            d.node,
            d.local_id,
            ago(d.stamp_ns, now_ns),
            d.detail
        ));
    }
    out
}

/// One line about a sensor edge for `homeseek nodes` (and the demo).
pub fn edge_status_line(st: &EdgeStatus) -> String {
    let state = if st.available {
        "camera ok".to_string()
    } else {
        format!(
            "CAMERA UNAVAILABLE ({})",
            st.reason.as_deref().unwrap_or("no reason given")
        )
    };
    let battery = st
        .remaining
        .map(|r| format!(", battery {:.0} %", r * 100.0))
        .unwrap_or_default();
    let model = match (st.model_version, &st.model_refused) {
        (Some(v), None) => format!(" (the cloud's model {v})"),
        (Some(v), Some(why)) => format!(" (the cloud's model {v}; refused {why})"),
        (None, Some(why)) => format!(" (its own model; the cloud's refused: {why})"),
        (None, None) => String::new(),
    };
    format!(
        "{:<10} {} ({state}; {} frames, {} skipped, {} placed, {} taken, {} waiting, {} wakes; {} clusters{model}, TH_tag {:.2}; {:.1} J, {:.2} mW average{battery})",
        "edge-cam",
        st.node,
        st.frames,
        st.skipped,
        st.placed,
        st.taken,
        st.pending,
        st.wakes,
        st.clusters,
        st.th_tag,
        st.energy_mj / 1000.0,
        st.average_mw,
    )
}

/// A notice as `search` says it: its sentence, then position, tier, search
/// id, where its evidence is and the residual, one line each.
pub fn describe_notice(n: &Notice, home: &str) -> String {
    let mut out = String::new();
    let mut line = |l: String| {
        out.push_str(&l);
        out.push('\n');
    };
    line(n.text.clone());
    if let Some([x, y, z]) = n.position_m {
        line(format!("  position: ({x:.2}, {y:.2}, {z:.2}) m"));
    }
    let tier = if n.tier == 1 {
        "store"
    } else {
        "active search"
    };
    match &n.by {
        Some(by) => line(format!("  tier {} ({tier}), by {by}", n.tier)),
        None => line(format!(
            "  tier {} ({tier}): {}",
            n.tier,
            n.outcome.as_str()
        )),
    }
    if let Some(id) = n.search_id {
        line(format!("  search {id}"));
    }
    if let Some(s) = &n.sighting {
        line(format!(
            "  evidence: homeseek/{home}/edge/{}/image/{} (and roo/{})",
            s.node, s.local_id, s.local_id
        ));
    }
    if let Some(r) = n.residual {
        line(format!(
            "  probability it is somewhere not yet searched: {r:.3}"
        ));
    }
    out
}

/// An answer indented under a question: `-> ` before its first line, its
/// other lines aligned under it.
pub fn indented(answer: &str) -> String {
    let mut out = String::new();
    for (i, l) in answer.lines().enumerate() {
        match i {
            0 => out.push_str(&format!("    -> {l}\n")),
            _ => out.push_str(&format!("       {}\n", l.trim_start())),
        }
    }
    out
}

/// An edge's report as the demo shows it: seconds since `t0_ns`, node,
/// placed or taken, the tags with their scores, and where.
pub fn event_line(e: &ObjectEvent, t0_ns: u64) -> String {
    let tags: Vec<String> = e
        .tags
        .iter()
        .map(|t| format!("{} {:.2}", t.tag, t.score))
        .collect();
    let at = e
        .position_m
        .map(|[x, y, z]| format!(" at ({x:.2}, {y:.2}, {z:.2}) m"))
        .unwrap_or_default();
    format!(
        "{:>5.0} s  {:<11} {:<6} {}{at}",
        e.stamp_ns.saturating_sub(t0_ns) as f64 / 1e9,
        e.node.as_str(),
        e.kind.as_str(),
        tags.join(", ")
    )
}

#[cfg(test)]
mod tests {
    use homeseek_keyexprs::agents::Outcome;
    use homeseek_keyexprs::{Id, Sighting, Source, Tag};

    use super::*;

    #[test]
    fn an_edge_line_says_which_model_it_recognises_with_and_a_refusal() {
        let mut st = EdgeStatus {
            node: Id::new("cam1").unwrap(),
            stamp_ns: 1,
            available: true,
            source: "sim".into(),
            reason: None,
            frames: 1,
            skipped: 0,
            reopens: 0,
            placed: 0,
            taken: 0,
            pending: 0,
            wakes: 0,
            stored: 0,
            clusters: 3,
            th_tag: 0.3,
            energy_mj: 0.0,
            average_mw: 0.0,
            remaining: None,
            by_state: Vec::new(),
            sent_ns: None,
            disk_free_bytes: None,
            model_version: None,
            model_refused: None,
        };
        assert!(edge_status_line(&st).contains("3 clusters, TH_tag"));
        st.model_version = Some(4);
        assert!(edge_status_line(&st).contains("3 clusters (the cloud's model 4), TH_tag"));
        st.model_refused = Some("version 5: model: cannot decode".into());
        assert!(
            edge_status_line(&st).contains("refused version 5: model: cannot decode"),
            "{}",
            edge_status_line(&st)
        );
    }

    #[test]
    fn an_agent_line_says_what_it_learned_of_its_team_or_why_not() {
        use homeseek_keyexprs::agents::{AgentKind, LearnedLimits};
        let id = |s: &str| homeseek_keyexprs::Id::new(s).unwrap();
        let mut c = AgentCaps {
            agent: id("robot-a"),
            kind: AgentKind::Robot,
            sensors: vec!["camera".into()],
            map: "lpr-1".into(),
            res_m: 0.1,
            nx: 1,
            ny: 1,
            layers: 1,
            visible: vec![1],
            speed_m_s: 0.4,
            hfov_deg: 58.0,
            busy: false,
            running: None,
            learned: None,
        };
        assert_eq!(
            agent_caps_line(&c),
            "agent      robot-a (robot, camera, map lpr-1, idle)"
        );
        c.learned = Some(LearnedLimits {
            searches: 3,
            reach_of: vec![id("ptz-se"), id("robot-a")],
            misses_of: Vec::new(),
            refused: None,
        });
        assert!(
            agent_caps_line(&c).ends_with(
                "idle; learned from 3 searches where ptz-se and robot-a look and where nobody missed)"
            ),
            "{}",
            agent_caps_line(&c)
        );
        c.learned = Some(LearnedLimits {
            searches: 0,
            reach_of: Vec::new(),
            misses_of: Vec::new(),
            refused: Some("limits-robot-a-lpr-1-100mm.cbor: version 0".into()),
        });
        assert!(agent_caps_line(&c)
            .ends_with("learned limits not used: limits-robot-a-lpr-1-100mm.cbor: version 0)"));
    }

    #[test]
    fn utc_formats_known_dates() {
        assert_eq!(utc(0), "1970-01-01 00:00:00 UTC");
        assert_eq!(
            utc(1_798_000_000 * 1_000_000_000),
            "2026-12-23 04:26:40 UTC"
        );
        assert_eq!(utc(951_782_400 * 1_000_000_000), "2000-02-29 00:00:00 UTC");
        assert_eq!(utc(u64::MAX), "2554-07-21 23:34:33 UTC");
    }

    #[test]
    fn ages_read_as_people_say_them() {
        let s = 1_000_000_000u64;
        let now = 1_000_000 * s;
        assert_eq!(ago(now, now), "just now");
        assert_eq!(ago(now - s, now), "1 second ago");
        assert_eq!(ago(now - 5 * s, now), "5 seconds ago");
        assert_eq!(ago(now - 60 * s, now), "1 minute ago");
        assert_eq!(ago(now - 180 * s, now), "3 minutes ago");
        assert_eq!(ago(now - 5400 * s, now), "1 hour ago");
        assert_eq!(ago(now - 7200 * s, now), "2 hours ago");
        assert_eq!(ago(now - 47 * 3600 * s, now), "47 hours ago");
        assert_eq!(ago(now - 2 * 86400 * s, now), "2 days ago");
        assert_eq!(ago(now + s, now), "in the future (clock skew)");
        assert_eq!(counted(1, "look"), "1 look");
        assert_eq!(counted(21, "look"), "21 looks");
        let names = |v: &[&str]| listed(&v.iter().map(|s| s.to_string()).collect::<Vec<_>>());
        assert_eq!(names(&["a"]), "a");
        assert_eq!(names(&["a", "b"]), "a and b");
        assert_eq!(names(&["a", "b", "c"]), "a, b and c");
    }

    #[test]
    fn a_length_of_time_is_positive_and_named_when_bad() {
        assert_eq!(
            parse_span("--every", "90s").unwrap(),
            std::time::Duration::from_secs(90)
        );
        assert_eq!(
            parse_span("--every", "2h").unwrap(),
            std::time::Duration::from_secs(7200)
        );
        let e = parse_span("--every", "0s").unwrap_err();
        assert!(e.to_string().contains("--every"), "{e}");
        assert!(parse_span("--every", "soon").is_err());
        assert!(parse_span("--every", "-5m").is_err());
    }

    #[test]
    fn times_are_ns_or_ages() {
        let now = 10_000 * 1_000_000_000;
        assert_eq!(parse_time("--after", "123", now).unwrap(), 123);
        assert_eq!(
            parse_time("--after", "2h", now).unwrap(),
            now - 7200 * 1_000_000_000
        );
        assert_eq!(
            parse_time("--after", "30m", now).unwrap(),
            now - 1800 * 1_000_000_000
        );
        assert_eq!(
            parse_time("--after", "3d", now * 100).unwrap(),
            now * 100 - 3 * 86400 * 1_000_000_000
        );
        assert_eq!(
            parse_time("--after", "90s", now).unwrap(),
            now - 90 * 1_000_000_000
        );
        assert_eq!(
            parse_time("--after", "1.5h", now).unwrap(),
            now - 5400 * 1_000_000_000
        );
        assert_eq!(parse_time("--after", "1000d", now).unwrap(), 0, "saturates");
        assert!(parse_time("--after", "yesterday", now).is_err());
        assert!(parse_time("--after", "-5m", now).is_err());
        assert!(parse_time("--after", "", now).is_err());
        assert!(
            parse_time("--after", "5é", now).is_err(),
            "regression: a multi-byte suffix"
        );
    }

    fn location(now: u64) -> Location {
        let s = 1_000_000_000u64;
        Location {
            tag: Tag::new("book").unwrap(),
            event_id: 7,
            stamp_ns: now - 180 * s,
            position_m: Some([1.5, 1.25, 0.75]),
            tags: vec![Tag::new("book").unwrap()],
            sightings: vec![Sighting {
                node: Id::new("cam-desk-a").unwrap(),
                local_id: 3,
            }],
            source: Source::Tracking,
            kind: EventKind::Placed,
            received_ns: now - 179 * s,
            confirmed: true,
            invalid: false,
            retired_ns: Some(now - 60 * s),
            place: None,
            taken_since: None,
        }
    }

    #[test]
    fn a_location_says_place_age_history_and_who() {
        let now = 1_800_000_000 * 1_000_000_000;
        let text = describe_location(&location(now), now);
        assert_eq!(
            text,
            "book: at (1.50, 1.25, 0.75) m, 3 minutes ago (2027-01-15 07:57:00 UTC) [taken away 1 minute ago, confirmed]\n    seen by cam-desk-a"
        );
    }

    #[test]
    fn a_location_with_a_place_says_it_in_words_first() {
        let now = 1_800_000_000 * 1_000_000_000;
        let mut loc = location(now);
        loc.place = Some("on top of the desk desk-1".into());
        loc.tags.push(Tag::new("notebook").unwrap());
        loc.sightings.push(Sighting {
            node: Id::new("cam-desk-b").unwrap(),
            local_id: 4,
        });
        loc.sightings.push(Sighting {
            node: Id::new("cam-desk-a").unwrap(),
            local_id: 9,
        });
        let text = describe_location(&loc, now);
        assert!(
            text.starts_with("book: on top of the desk desk-1, 3 minutes ago (")
                && text.ends_with("seen by cam-desk-a and cam-desk-b; also tagged notebook"),
            "{text}"
        );
    }

    #[test]
    fn an_old_answer_says_what_happened_since() {
        let now = 1_800_000_000 * 1_000_000_000;
        let mut loc = location(now);
        loc.retired_ns = None;
        loc.taken_since = Some(homeseek_keyexprs::TakenSince {
            event_id: 7,
            stamp_ns: now - 7200 * 1_000_000_000,
            nodes: vec![
                Id::new("cam-desk-a").unwrap(),
                Id::new("cam-desk-b").unwrap(),
            ],
            place: Some("on top of the desk-1".into()),
        });
        let text = describe_location(&loc, now);
        assert!(
            text.ends_with(
                "\n    but cam-desk-a and cam-desk-b saw it taken away from on top of the desk-1 \
                 2 hours ago, so it may not be there now"
            ),
            "{text}"
        );
    }

    #[test]
    fn a_notice_says_its_sentence_then_its_evidence() {
        let n = Notice {
            stamp_ns: 0,
            tag: Tag::new("keys").unwrap(),
            found: true,
            outcome: Outcome::Found,
            search_id: Some(42),
            tier: 2,
            by: Some("robot-ubot5".into()),
            position_m: Some([2.0, 1.0, 0.5]),
            place: None,
            sighting: Some(Sighting {
                node: Id::new("robot-ubot5").unwrap(),
                local_id: 9,
            }),
            residual: Some(0.125),
            text: "The keys are on the bed.".into(),
        };
        let lines: Vec<String> = describe_notice(&n, "home")
            .lines()
            .map(String::from)
            .collect();
        assert_eq!(
            lines,
            [
                "The keys are on the bed.",
                "  position: (2.00, 1.00, 0.50) m",
                "  tier 2 (active search), by robot-ubot5",
                "  search 42",
                "  evidence: homeseek/home/edge/robot-ubot5/image/9 (and roo/9)",
                "  probability it is somewhere not yet searched: 0.125",
            ]
        );
    }
}
