//! `homeseek nodes`: the live homeseek nodes, with what sensor edges and
//! search agents say of themselves.

use anyhow::Result;

use crate::common::Common;

pub async fn run(common: &Common) -> Result<()> {
    let home = common.home()?;
    let session = common.open().await?;
    let keys = homeseek_zenoh::alive_settled(
        &session,
        &homeseek_keyexprs::keys::NodesAll::new(home.clone()).to_string(),
        common.timeout()?,
    )
    .await?;
    // The session has settled on the nodes: the agents are known by now
    // (an agent also holds a node token).
    let agents = homeseek_zenoh::alive(
        &session,
        &homeseek_keyexprs::keys::AgentsAll::new(home.clone()).to_string(),
        common.timeout()?,
    )
    .await?;
    if keys.is_empty() && agents.is_empty() {
        println!("no live homeseek nodes");
    }
    for k in keys {
        match homeseek_keyexprs::keys::NodeAliveKey::parse(&k) {
            Ok(n) => println!("{:<10} {}", n.role.as_str(), n.node),
            Err(_) => println!("{k}"),
        }
    }
    // What the gateway knows of the cloud, when it escalates.
    let stats = homeseek_zenoh::query::<homeseek_keyexprs::StoreStats>(
        &session,
        &homeseek_keyexprs::keys::StoreStatsKey::new(home.clone()).to_string(),
        None,
        common.timeout()?,
    )
    .await?;
    for (_, st) in stats.into_iter().flatten() {
        if let Some(c) = &st.cloud {
            println!(
                "{}",
                homeseek_words::cloud_status_lines(c, crate::common::now_ns())
            );
        }
    }
    // Sensor edges, with what their status says.
    let statuses = homeseek_zenoh::query::<homeseek_keyexprs::edge::EdgeStatus>(
        &session,
        &homeseek_keyexprs::keys::EdgeStatusAll::new(home.clone()).to_string(),
        None,
        common.timeout()?,
    )
    .await?;
    for r in statuses {
        match r {
            Ok((_, st)) => println!("{}", homeseek_words::edge_status_line(&st)),
            Err(e) => println!("{:<10} (bad status: {e})", "edge"),
        }
    }
    // Search agents, with what their capabilities say.
    for k in agents {
        let Ok(a) = homeseek_keyexprs::keys::AgentAliveKey::parse(&k) else {
            println!("{k}");
            continue;
        };
        let caps_key =
            homeseek_keyexprs::keys::AgentCapsKey::new(home.clone(), a.agent.clone()).to_string();
        match homeseek_zenoh::query_one::<homeseek_keyexprs::agents::AgentCaps>(
            &session,
            &caps_key,
            None,
            common.timeout()?,
        )
        .await
        {
            Ok(c) => println!("{}", homeseek_words::agent_caps_line(&c)),
            Err(e) => println!("{:<10} {} (no capabilities: {e})", "agent", a.agent),
        }
    }
    session.close().await.ok();
    Ok(())
}
