//! The repository's copy of the lab's reference data must equal the
//! original in the lab's shared folder: `$TACTILE_SHARED_DIR/reference`
//! if set (`make test` sets it when `../shared/reference` exists), else
//! `../shared/reference` beside the checkout. With `TACTILE_SHARED_DIR` or
//! `CI` set the comparison is mandatory (CI has a copy of `shared/` beside
//! the clone); elsewhere a missing original is reported as not compared.

mod common;

use std::path::Path;

#[test]
fn bundled_reference_data_matches_the_shared_original() {
    let copy = common::reference_dir();
    assert!(
        copy.join("hhd/nhhd_cases.json").is_file(),
        "the bundled copy is missing"
    );
    let configured = std::env::var_os("TACTILE_SHARED_DIR");
    let original = match &configured {
        Some(dir) => Path::new(dir).join("reference"),
        None => Path::new(env!("CARGO_MANIFEST_DIR")).join("../../shared/reference"),
    };
    if !original.is_dir() {
        assert!(
            configured.is_none() && std::env::var_os("CI").is_none(),
            "{} is missing: with TACTILE_SHARED_DIR or CI set the bundled reference data \
             must be compared with the shared original",
            original.display()
        );
        eprintln!(
            "NOT COMPARED: the bundled reference data was not checked against the shared \
             original, because {} does not exist (set TACTILE_SHARED_DIR to the shared folder)",
            original.display()
        );
        return;
    }
    let mut compared = 0;
    for sub in ["hhd", "pipeline"] {
        for entry in std::fs::read_dir(original.join(sub)).unwrap() {
            let path = entry.unwrap().path();
            let name = path.file_name().unwrap();
            let ours = std::fs::read(copy.join(sub).join(name))
                .unwrap_or_else(|e| panic!("{sub}/{name:?} missing from the copy: {e}"));
            assert!(
                ours == std::fs::read(&path).unwrap(),
                "{sub}/{name:?} differs from the original"
            );
            compared += 1;
        }
    }
    assert!(compared >= 14, "compared only {compared} files");
    eprintln!("compared {compared} files with {}", original.display());
}
