//! A store an installer can keep, over a running `homeseek gateway`:
//! forget, rename and merge tags, back up while sightings arrive, and
//! restore (refused while the gateway holds the store).

mod support;

use std::time::Duration;

use homeseek_keyexprs::EventKind::Placed;
use support::*;

const T: Duration = Duration::from_secs(10);

fn cli(gw: &GatewayProc, args: &[&str]) -> std::process::Output {
    let mut all = gw.cli_flags();
    all.extend(args.iter().map(|a| a.to_string()));
    let refs: Vec<&str> = all.iter().map(String::as_str).collect();
    run(&refs, None)
}

fn said(o: &std::process::Output) -> String {
    format!("{}{}", stdout(o), String::from_utf8_lossy(&o.stderr))
}

#[tokio::test(flavor = "multi_thread")]
async fn tags_are_edited_and_the_store_backed_up_and_restored_over_a_running_gateway() {
    let dir = TempDir::new("keep");
    let db = dir.path("g.db");
    let mut gw = GatewayProc::start(&dir, "home", free_port(), &db);
    let s = session(&[gw.port]).await;
    wait_for_role(&s, "home", "gateway", T).await;
    let t0 = now() - 3_600_000_000_000;
    let at = Some([1.0, 1.0, 0.75]);
    for (i, t) in ["keyring", "mug", "cup", "book"].iter().enumerate() {
        put(
            &s,
            "home",
            &sighting("cam-1", i as u64 + 1, t0 + i as u64, Placed, &[t], at),
        )
        .await;
    }
    wait_stats(&s, "home", "four sightings", |st| st.events >= 4).await;

    // Backed up while sightings keep arriving: the copy is whole and checked.
    let writer = {
        let s = s.clone();
        tokio::spawn(async move {
            for i in 0..200u64 {
                put(
                    &s,
                    "home",
                    &sighting("cam-2", i + 1, t0 + 100 + i, Placed, &["pen"], at),
                )
                .await;
            }
        })
    };
    let copy = dir.path("backup.db");
    let out = run(
        &[
            "backup",
            "--db",
            db.to_str().unwrap(),
            copy.to_str().unwrap(),
        ],
        None,
    );
    assert!(out.status.success(), "{}", said(&out));
    assert!(said(&out).contains("checked clean"), "{}", said(&out));
    writer.await.unwrap();
    wait_stats(&s, "home", "the pens", |st| st.events >= 204).await;

    // Edits through the gateway, each answered once durably written.
    let out = cli(&gw, &["rename", "keyring", "keys"]);
    assert!(out.status.success(), "{}", said(&out));
    assert!(
        stdout(&out).contains("keyring is now keys: 1 event moved"),
        "{}",
        said(&out)
    );
    let out = cli(&gw, &["merge", "mug", "cup"]);
    assert!(out.status.success(), "{}", said(&out));
    let out = cli(&gw, &["forget", "book"]);
    assert!(out.status.success(), "{}", said(&out));
    assert!(stdout(&out).contains("forgot book"), "{}", said(&out));
    // Refusals name what is wrong and change nothing.
    let out = cli(&gw, &["rename", "keys", "cup"]);
    assert!(!out.status.success());
    assert!(
        said(&out).contains("merge into it instead"),
        "{}",
        said(&out)
    );
    let out = cli(&gw, &["forget", "vase"]);
    assert_eq!(out.status.code(), Some(3), "{}", said(&out));
    let out = cli(&gw, &["forget", "pen", "cup"]);
    assert!(said(&out).contains("into"), "{}", said(&out));
    // The node still says keyring: stored as keys.
    put(
        &s,
        "home",
        &sighting("cam-1", 10, now(), Placed, &["keyring"], at),
    )
    .await;
    wait_stats(&s, "home", "the new keyring", |st| st.events >= 205).await;
    let out = cli(&gw, &["get", "keys"]);
    assert!(
        stdout(&out).starts_with("keys: ") && stdout(&out).contains("just now"),
        "{}",
        said(&out)
    );
    let out = cli(&gw, &["get", "book"]);
    assert_eq!(out.status.code(), Some(3), "{}", said(&out));

    // Restore is refused while the gateway holds the store.
    let restore = |db: &std::path::Path| {
        run(
            &[
                "restore",
                "--db",
                db.to_str().unwrap(),
                copy.to_str().unwrap(),
            ],
            None,
        )
    };
    let out = restore(&db);
    assert!(!out.status.success());
    assert!(said(&out).contains("stop the gateway"), "{}", said(&out));
    assert_eq!(gw.proc.term().code(), Some(0));
    let out = restore(&db);
    assert!(out.status.success(), "{}", said(&out));
    assert!(
        said(&out).contains("the store it replaced is kept as"),
        "{}",
        said(&out)
    );
    // The restored store answers as at the backup: before the edits.
    gw = GatewayProc::start(&dir, "home", gw.port, &db);
    wait_for_role(&s, "home", "gateway", T).await;
    let st = wait_stats(&s, "home", "the restored store", |_| true).await;
    assert!((4..205).contains(&st.events), "{st:?}");
    for t in ["keyring", "mug", "book"] {
        let out = cli(&gw, &["get", t]);
        assert!(out.status.success(), "{t}: {}", said(&out));
    }
}
