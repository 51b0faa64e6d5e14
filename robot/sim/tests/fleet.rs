//! `homeseek sim`'s plan: the default agents are the robot and a numbered
//! PTZ camera on every mount, poses are parsed or drawn from the seed in a
//! fixed order, and a bad argument is refused with the sentence that says
//! what to give.

use std::path::{Path, PathBuf};

use homeseek_search::agent::{AgentSpec, Pose};
use homeseek_search::grid::Grid;
use homeseek_search::map::HomeMap;
use homeseek_search::objects::Catalogue;
use homeseek_sim::fleet::{agent_id, parse_agent_arg, plan, FleetError, FleetSpec};
use homeseek_sim::SimHome;
use rand::SeedableRng;
use rand_xoshiro::Xoshiro256PlusPlus;

fn deploy(rel: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../../deploy")
        .join(rel)
}

fn spec(agents: &[String], place: &[&str], seed: u64) -> FleetSpec {
    FleetSpec {
        map: deploy("maps/lpr-1.toml"),
        catalogue: deploy("objects/catalogue.toml"),
        agents: agents.to_vec(),
        agents_dir: deploy("agents"),
        place: place.iter().map(|s| s.to_string()).collect(),
        seed,
        speedup: 20.0,
        res_m: 0.05,
        stop_below: 0.01,
    }
}

fn refusal(s: &FleetSpec) -> String {
    match plan(s) {
        Ok(_) => panic!("{s:?} was planned"),
        Err(e) => e.to_string(),
    }
}

#[test]
fn by_default_the_robot_and_a_numbered_ptz_camera_on_every_mount() {
    let fleet = plan(&spec(&[], &["book"], 1)).unwrap();
    assert_eq!(fleet.map.camera_mounts.len(), 4);
    let ids: Vec<&str> = fleet.agents.iter().map(|a| a.id.as_str()).collect();
    assert_eq!(
        ids,
        [
            "robot-ubot5",
            "ptz-evi-d100-0",
            "ptz-evi-d100-1",
            "ptz-evi-d100-2",
            "ptz-evi-d100-3"
        ]
    );
    for (m, a) in fleet.agents[1..].iter().enumerate() {
        assert!(matches!(a.spec, AgentSpec::Ptz(_)));
        assert_eq!(a.pose, Pose::Mount(m));
    }
    let AgentSpec::Robot(robot) = &fleet.agents[0].spec else {
        panic!("the first agent is not the robot");
    };
    let Pose::At(x, y) = fleet.agents[0].pose else {
        panic!("the robot is on a mount");
    };
    assert!(!fleet.map.blocks_base(x, y, robot.radius_m + 0.1));
    assert_eq!(fleet.truth.len(), 1);
    assert_eq!(fleet.truth[0].class, "book");
    assert_eq!(fleet.backend.home.truth(), &fleet.truth[..]);
    assert_eq!(fleet.backend.frame_px, (320, 240));
}

#[test]
fn the_draws_replay_from_the_seed_in_their_order() {
    let seed = 7;
    let fleet = plan(&spec(&[], &["book", "screwdriver", "book"], seed)).unwrap();
    // The placements, in turn, from one generator seeded with the seed.
    let map = HomeMap::load(&deploy("maps/lpr-1.toml")).unwrap();
    let grid = Grid::new(&map, 0.05).unwrap();
    let mut home = SimHome::new(
        map.clone(),
        Catalogue::load(&deploy("objects/catalogue.toml")).unwrap(),
    );
    let mut rng = Xoshiro256PlusPlus::seed_from_u64(seed);
    for (want, class) in fleet.truth.iter().zip(["book", "screwdriver", "book"]) {
        assert_eq!(&home.place_by_prior(&grid, class, &mut rng).unwrap(), want);
    }
    // The robot's free spot, from a generator of its own.
    let AgentSpec::Robot(robot) = &fleet.agents[0].spec else {
        panic!("the first agent is not the robot");
    };
    let (x, y) = map
        .free_spot(
            robot.radius_m + 0.1,
            &mut Xoshiro256PlusPlus::seed_from_u64(seed ^ 0xB0B),
        )
        .unwrap();
    assert_eq!(fleet.agents[0].pose, Pose::At(x, y));

    let again = plan(&spec(&[], &["book", "screwdriver", "book"], seed)).unwrap();
    assert_eq!(again.truth, fleet.truth);
    assert_eq!(again.agents, fleet.agents);
    let other = plan(&spec(&[], &["book", "screwdriver", "book"], seed + 1)).unwrap();
    assert_ne!(other.agents[0].pose, fleet.agents[0].pose);
    assert_ne!(other.truth, fleet.truth);
}

#[test]
fn agents_asked_for_keep_their_poses_and_are_numbered_only_when_repeated() {
    let robot = deploy("agents/robot-ubot5.toml").display().to_string();
    let ptz = deploy("agents/ptz-evi-d100.toml").display().to_string();
    let fleet = plan(&spec(
        &[
            format!("{robot}@1.5, 2.25"),
            format!("{ptz}@2"),
            ptz.clone(),
        ],
        &[],
        1,
    ))
    .unwrap();
    let got: Vec<(&str, Pose)> = fleet
        .agents
        .iter()
        .map(|a| (a.id.as_str(), a.pose))
        .collect();
    assert_eq!(
        got,
        [
            ("robot-ubot5", Pose::At(1.5, 2.25)),
            ("ptz-evi-d100-0", Pose::Mount(2)),
            // A PTZ camera without a pose takes the first mount not yet
            // given to one without a pose.
            ("ptz-evi-d100-1", Pose::Mount(0)),
        ]
    );
    assert!(fleet.truth.is_empty());
    assert_eq!(
        parse_agent_arg("a/b.toml@1,2"),
        (PathBuf::from("a/b.toml"), Some("1,2".into()))
    );
    assert_eq!(
        parse_agent_arg("a/b.toml"),
        (PathBuf::from("a/b.toml"), None)
    );
    assert_eq!(agent_id("x", 0, 1).unwrap().as_str(), "x");
    assert_eq!(agent_id("x", 3, 4).unwrap().as_str(), "x-3");
}

#[test]
fn bad_arguments_are_refused_with_what_to_give() {
    let robot = deploy("agents/robot-ubot5.toml").display().to_string();
    let ptz = deploy("agents/ptz-evi-d100.toml").display().to_string();
    let cases = [
        (
            vec![format!("{robot}@1,x")],
            "agent pose `1,x`: give X,Y in metres",
        ),
        (
            vec![format!("{robot}@1,2,3")],
            "agent pose `1,2,3`: give X,Y in metres",
        ),
        (
            vec![format!("{ptz}@north")],
            "agent pose `north`: give a mount index",
        ),
    ];
    for (agents, want) in cases {
        assert_eq!(refusal(&spec(&agents, &[], 1)), want);
    }
    let mut s = spec(&[], &[], 1);
    s.speedup = -1.0;
    assert_eq!(refusal(&s), "--speedup -1: give 0 (flat out) to 10000");
    let mut s = spec(&[], &[], 1);
    s.stop_below = 1.0;
    assert_eq!(refusal(&s), "--stop-below 1: give 0 to below 1");
    let e = plan(&spec(&[], &["nonesuch"], 1)).err().unwrap();
    assert!(
        matches!(&e, FleetError::Place { class, .. } if class == "nonesuch"),
        "{e}"
    );
    assert_eq!(e.to_string(), "--place nonesuch");
    // The cause is kept for the command line to add.
    assert!(std::error::Error::source(&e).is_some());
}
