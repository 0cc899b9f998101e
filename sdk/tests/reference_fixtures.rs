//! The repository's copy of the lab's reference data must equal the
//! original where the original is present (a developer machine with the
//! shared folder beside the checkout); CI clones have only the copy.

mod common;

use std::path::Path;

#[test]
fn bundled_reference_data_matches_the_shared_original() {
    let copy = common::reference_dir();
    assert!(
        copy.join("hhd/nhhd_cases.json").is_file(),
        "the bundled copy is missing"
    );
    let original = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../shared/reference");
    if !original.is_dir() {
        eprintln!("no {} here: nothing to compare with", original.display());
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
}
