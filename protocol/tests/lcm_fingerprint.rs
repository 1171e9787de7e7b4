//! Every Rust fingerprint against the constant Debian's lcm-gen emits for
//! the same .lcm file (`lcm-gen -c` writes the struct hash as a literal in
//! `<package>_<name>.c`); and every .lcm file has a Rust type.

mod lcm_support;
use lcm_support::*;

/// The `(uint64_t)0x...LL` struct-hash literal in lcm-gen's C output.
fn c_base_hash(dir: &std::path::Path, lcm_type: &str) -> u64 {
    let file = dir.join(format!("{}.c", lcm_type.replace('.', "_")));
    let src = std::fs::read_to_string(&file)
        .unwrap_or_else(|e| panic!("{}: {e} (no .lcm file for {lcm_type}?)", file.display()));
    let marker = "uint64_t hash = (uint64_t)0x";
    let start = src.find(marker).expect("hash literal in lcm-gen output") + marker.len();
    let hex: String = src[start..]
        .chars()
        .take_while(|c| c.is_ascii_hexdigit())
        .collect();
    assert_eq!(hex.len(), 16, "{hex}");
    u64::from_str_radix(&hex, 16).unwrap()
}

#[test]
fn fingerprints_match_lcm_gen() {
    let dir = temp_dir("fp");
    let d = dir.to_str().unwrap();
    lcm_gen(&["-c", "--c-cpath", d, "--c-hpath", d]);
    let mut checked = 0;
    for_each_type!(M => {
        let expected = c_base_hash(&dir, M::LCM_TYPE);
        println!("{:28} base hash {:#018x} fingerprint {:#018x}", M::LCM_TYPE, M::BASE_HASH, M::FINGERPRINT);
        assert_eq!(M::BASE_HASH, expected, "{}: Rust member list differs from the .lcm file", M::LCM_TYPE);
        // The generated code rotates the (nested-type-free) hash left by one.
        assert_eq!(M::FINGERPRINT, expected.rotate_left(1), "{}", M::LCM_TYPE);
        checked += 1;
    });
    assert_eq!(checked, TYPE_COUNT);
    // Every .lcm file has a Rust type (one struct per file here).
    assert_eq!(
        lcm_files().len(),
        TYPE_COUNT,
        "a .lcm file without a Rust type?"
    );
    let _ = std::fs::remove_dir_all(&dir);
}

/// The hash notices a renamed member, a changed dimension, a changed type:
/// the check above can fail.
#[test]
fn fingerprint_is_sensitive() {
    use protocol::lcm::fingerprint::{base_hash, Dim, Member};
    let a = [Member {
        name: "q",
        lcm_type: "double",
        dims: &[Dim::Const("10")],
    }];
    let b = [Member {
        name: "r",
        lcm_type: "double",
        dims: &[Dim::Const("10")],
    }];
    let c = [Member {
        name: "q",
        lcm_type: "double",
        dims: &[Dim::Const("11")],
    }];
    let d = [Member {
        name: "q",
        lcm_type: "float",
        dims: &[Dim::Const("10")],
    }];
    let e = [Member {
        name: "q",
        lcm_type: "double",
        dims: &[Dim::Var("10")],
    }];
    let h: Vec<u64> = [&a[..], &b, &c, &d, &e]
        .iter()
        .map(|m| base_hash(m))
        .collect();
    for i in 0..h.len() {
        for j in i + 1..h.len() {
            assert_ne!(h[i], h[j], "{i} {j}");
        }
    }
}
