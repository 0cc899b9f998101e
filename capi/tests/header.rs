//! The committed header is what cbindgen makes of the current sources.
//! `TACTILE_BLESS_HEADER=1` rewrites it when it differs, and says so (only
//! `make header` sets it; without it a stale header fails the test).

use std::path::Path;

fn generate() -> String {
    let crate_dir = env!("CARGO_MANIFEST_DIR");
    let config = cbindgen::Config::from_file(Path::new(crate_dir).join("cbindgen.toml"))
        .expect("cbindgen.toml");
    let bindings = cbindgen::Builder::new()
        .with_crate(crate_dir)
        .with_config(config)
        .generate()
        .expect("cbindgen generates the header");
    let mut out = Vec::new();
    bindings.write(&mut out);
    String::from_utf8(out).expect("UTF-8 header")
}

#[test]
fn the_committed_header_is_current() {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../include/tactile.h");
    let fresh = generate();
    let committed = std::fs::read_to_string(&path).unwrap_or_default();
    // Only `make header` sets the variable (the Makefile unexports it
    // everywhere else): then a differing header is rewritten, and the run
    // says so; without it, a differing header fails.
    let bless = std::env::var_os("TACTILE_BLESS_HEADER").is_some();
    assert!(
        !(bless && std::env::var_os("CI").is_some()),
        "TACTILE_BLESS_HEADER is set under CI: the header is checked there, never rewritten"
    );
    if committed != fresh && bless {
        std::fs::create_dir_all(path.parent().unwrap()).unwrap();
        std::fs::write(&path, &fresh).unwrap();
        assert_eq!(std::fs::read_to_string(&path).unwrap(), fresh);
        eprintln!(
            "TACTILE_BLESS_HEADER: rewrote {} from the sources: commit it",
            path.display()
        );
    } else {
        assert!(
            committed == fresh,
            "include/tactile.h differs from a fresh cbindgen run: run `make header` and commit it"
        );
    }
}

#[test]
fn only_tactile_symbols_and_no_rust_types_are_in_the_header() {
    let header = generate();
    for line in header
        .lines()
        .filter(|l| !l.trim_start().starts_with("*") && !l.trim_start().starts_with("/"))
    {
        for word in line.split(|c: char| !c.is_alphanumeric() && c != '_') {
            if word.ends_with("_t")
                || word.is_empty()
                || word.chars().next().unwrap().is_ascii_digit()
            {
                continue;
            }
            let c_words = [
                "typedef",
                "struct",
                "enum",
                "const",
                "char",
                "void",
                "double",
                "float",
                "size",
                "int",
                "unsigned",
                "include",
                "ifndef",
                "define",
                "endif",
                "ifdef",
                "extern",
                "C",
                "__cplusplus",
                "TACTILE_H",
            ];
            let ok = word.starts_with("tactile_")
                || word.starts_with("TACTILE_")
                || c_words.contains(&word)
                || [
                    "stddef",
                    "stdint",
                    "h",
                    "options",
                    "out",
                    "out_policy",
                    "out_controller",
                    "out_sensor",
                    "out_camera",
                ]
                .contains(&word)
                || word
                    .chars()
                    .all(|c| c.is_ascii_lowercase() || c == '_' || c.is_ascii_digit());
            assert!(
                ok,
                "unexpected identifier {word:?} in the header line: {line}"
            );
        }
    }
}
