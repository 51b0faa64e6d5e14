//! Which remote worker takes a request: rendezvous (highest random weight)
//! hashing. zenoh has no load-balanced queryable, so a sender spreads its
//! requests itself: every worker has its own key, and the sender ranks the
//! live workers for each request by `weight(worker, request)`, asking the
//! first and, after a timeout, the next.
//!
//! Every sender ranks alike (the weight is a fixed function of the names,
//! never of a process's random seed or build), and when a worker goes, only
//! the requests it ranked first move, each to its own next worker.

/// FNV-1a over the bytes, then SplitMix64's finaliser, so that names that
/// differ in one byte get unrelated weights.
fn mix(mut h: u64, bytes: &[u8]) -> u64 {
    for b in bytes {
        h ^= u64::from(*b);
        h = h.wrapping_mul(0x0000_0100_0000_01B3);
    }
    h
}

fn finish(mut z: u64) -> u64 {
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

/// The weight of `worker` for the request named `request`.
pub fn weight(worker: &str, request: &[u8]) -> u64 {
    let h = mix(0xCBF2_9CE4_8422_2325, worker.as_bytes());
    // A separator no name holds, so ("ab", "c") and ("a", "bc") differ.
    let h = mix(h, &[0xFF]);
    finish(mix(h, request))
}

/// The workers in the order a request should try them: highest weight
/// first, ties (never in practice) by name. Repeated names count once.
pub fn rank<'a, S: AsRef<str>>(workers: &'a [S], request: &[u8]) -> Vec<&'a str> {
    let mut ranked: Vec<(u64, &str)> = workers
        .iter()
        .map(|w| (weight(w.as_ref(), request), w.as_ref()))
        .collect();
    ranked.sort_by(|a, b| b.0.cmp(&a.0).then(a.1.cmp(b.1)));
    ranked.dedup_by(|a, b| a.1 == b.1);
    ranked.into_iter().map(|(_, w)| w).collect()
}

/// The request name of a node's sighting: `node`, a separator, `local_id`.
pub fn sighting(node: &str, local_id: u64) -> Vec<u8> {
    let mut out = Vec::with_capacity(node.len() + 9);
    out.extend_from_slice(node.as_bytes());
    out.push(0xFF);
    out.extend_from_slice(&local_id.to_be_bytes());
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_sender_ranks_alike_and_repeats_count_once() {
        let w = ["w1", "w2", "w3", "w2"];
        let r = rank(&w, &sighting("desk", 7));
        assert_eq!(r.len(), 3);
        assert_eq!(r, rank(&["w3", "w2", "w1"], &sighting("desk", 7)));
        // A fixed function of the names, the same in every build and on every
        // machine (a gateway and a tool built apart must agree): pinned.
        assert_eq!(weight("w1", &sighting("desk", 7)), 0xe48d_f57b_01f7_8c9b);
        assert_ne!(weight("w1", b"ab"), weight("w1a", b"b"));
    }

    #[test]
    fn requests_spread_evenly_and_a_gone_worker_moves_only_its_share() {
        let all = ["w1", "w2", "w3", "w4"];
        let n = 4000u64;
        let mut first = [0u32; 4];
        let mut moved = 0;
        let mut moved_wrongly = 0;
        for i in 0..n {
            let req = sighting("cam-a", i);
            let top = rank(&all, &req)[0];
            first[all.iter().position(|w| *w == top).unwrap()] += 1;
            let without_w3 = rank(&["w1", "w2", "w4"], &req)[0];
            if without_w3 != top {
                moved += 1;
                if top != "w3" {
                    moved_wrongly += 1;
                }
            }
        }
        // Each takes about a quarter (binomial sd ~27 for n = 4000).
        for (w, c) in all.iter().zip(first) {
            assert!((850..=1150).contains(&c), "{w} ranks first for {c} of {n}");
        }
        assert_eq!(moved, first[2], "exactly w3's requests move");
        assert_eq!(moved_wrongly, 0);
    }
}
