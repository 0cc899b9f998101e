//! Where the shipped policy models are found: one rule for every tool.
//!
//! A model is asked for by name (`hhd-sfe-pt`, or `hhd-sfe-pt.onnx`) and
//! looked for, in this order, in
//!
//! 1. `$TACTILE_MODELS_DIR` ([`MODELS_DIR_ENV`]), when set and not empty;
//! 2. the install prefix of the running program, `<exe dir>/../share/tactile/models`
//!    (`make install` puts the binary in `PREFIX/bin` and the models in
//!    `PREFIX/share/tactile/models`, as CMake's `TACTILE_MODELS_DIR` and
//!    pkg-config's `modelsdir` say);
//! 3. the source tree the program was built in: the nearest folder above
//!    the executable's that holds a workspace `Cargo.toml` and `models/`
//!    (`<repo>/target/debug/tactile` → `<repo>/models`).
//!
//! All three are found from the environment and the executable's own
//! path at run time; nothing of the build machine is compiled in, so an
//! installed copy moved elsewhere still finds its models, and one that
//! lost them says every place it looked.

use std::path::{Path, PathBuf};

use crate::error::{Error, Result};

/// The environment variable naming a folder of models, looked in first.
pub const MODELS_DIR_ENV: &str = "TACTILE_MODELS_DIR";

/// The shipped policy (trained for the `fast` preprocessing).
pub const DEFAULT_MODEL: &str = "hhd-sfe-pt";

/// The shipped linear baseline on the raw shear field.
pub const LINEAR_BASELINE_MODEL: &str = "linear-sf";

/// Which rule a folder of [`ModelDirs`] comes from.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ModelDirSource {
    /// `$TACTILE_MODELS_DIR`.
    Environment,
    /// `<exe dir>/../share/tactile/models`.
    InstallPrefix,
    /// `<workspace>/models` above the executable.
    SourceTree,
}

impl ModelDirSource {
    /// How the folder is named in messages.
    pub fn label(self) -> &'static str {
        match self {
            ModelDirSource::Environment => MODELS_DIR_ENV,
            ModelDirSource::InstallPrefix => "install prefix",
            ModelDirSource::SourceTree => "source tree",
        }
    }
}

/// One place models are looked for, or why a rule gave none.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ModelDir {
    /// The rule it comes from.
    pub source: ModelDirSource,
    /// The folder; `None` when the rule found no folder (the variable is
    /// not set, no workspace lies above the executable).
    pub path: Option<PathBuf>,
}

/// The folders models are looked for in, in order (see the module docs).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ModelDirs {
    dirs: Vec<ModelDir>,
}

impl ModelDirs {
    /// The folders for this process: its environment and its executable.
    pub fn discover() -> Self {
        let env = std::env::var_os(MODELS_DIR_ENV).map(PathBuf::from);
        let exe = std::env::current_exe().ok();
        Self::from_places(env, exe.as_deref())
    }

    /// The folders for a `$TACTILE_MODELS_DIR` of `env` and an executable
    /// at `exe` (what [`ModelDirs::discover`] passes; tests pass their own).
    pub fn from_places(env: Option<PathBuf>, exe: Option<&Path>) -> Self {
        let exe_dir = exe.and_then(Path::parent);
        let env = env.filter(|p| !p.as_os_str().is_empty());
        let prefix = exe_dir
            .and_then(Path::parent)
            .map(|prefix| prefix.join("share").join("tactile").join("models"));
        let source_tree = exe_dir.and_then(workspace_models);
        ModelDirs {
            dirs: vec![
                ModelDir {
                    source: ModelDirSource::Environment,
                    path: env,
                },
                ModelDir {
                    source: ModelDirSource::InstallPrefix,
                    path: prefix,
                },
                ModelDir {
                    source: ModelDirSource::SourceTree,
                    path: source_tree,
                },
            ],
        }
    }

    /// The places, in the order they are searched.
    pub fn dirs(&self) -> &[ModelDir] {
        &self.dirs
    }

    /// The first existing `NAME.onnx` in the folders. `name` may end in
    /// `.onnx`; it must be a file name, not a path.
    ///
    /// Errors: `name` is empty or has a path separator
    /// ([`crate::ErrorKind::InvalidArgument`]); no folder has it
    /// ([`crate::ErrorKind::Io`], not found, listing every place looked).
    pub fn find(&self, name: &str) -> Result<PathBuf> {
        let file = model_file_name(name)?;
        for dir in &self.dirs {
            if let Some(path) = &dir.path {
                let candidate = path.join(&file);
                if candidate.is_file() {
                    return Ok(candidate);
                }
            }
        }
        Err(Error::Io {
            path: PathBuf::from(&file),
            error: std::io::Error::new(
                std::io::ErrorKind::NotFound,
                format!("no such model; looked in {}", self.describe()),
            ),
        })
    }

    /// Every place, as `rule path` (or why the rule gave none), `; `-joined.
    pub fn describe(&self) -> String {
        self.dirs
            .iter()
            .map(|d| match &d.path {
                Some(p) => format!("{} {}", d.source.label(), p.display()),
                None => match d.source {
                    ModelDirSource::Environment => format!("{MODELS_DIR_ENV} (not set)"),
                    ModelDirSource::InstallPrefix => {
                        "install prefix (the executable's path is unknown)".to_string()
                    }
                    ModelDirSource::SourceTree => {
                        "source tree (no workspace with models/ above the executable)".to_string()
                    }
                },
            })
            .collect::<Vec<_>>()
            .join("; ")
    }
}

/// `NAME.onnx` of a model name, or why it is not one.
fn model_file_name(name: &str) -> Result<String> {
    let invalid = |reason: String| Error::InvalidArgument {
        what: "model name",
        reason,
    };
    let stem = name.strip_suffix(".onnx").unwrap_or(name);
    if stem.is_empty() || stem == "." || stem == ".." {
        return Err(invalid(format!("{name:?} names no model")));
    }
    if name.contains(['/', '\\']) || name.contains('\0') {
        return Err(invalid(format!(
            "{name:?} is a path; a model name is a file name like {DEFAULT_MODEL:?}"
        )));
    }
    Ok(format!("{stem}.onnx"))
}

/// The `models/` folder beside the nearest workspace `Cargo.toml` at or
/// above `dir`.
fn workspace_models(dir: &Path) -> Option<PathBuf> {
    dir.ancestors().find_map(|d| {
        let models = d.join("models");
        let manifest = std::fs::read_to_string(d.join("Cargo.toml")).ok()?;
        let is_workspace = manifest.lines().any(|l| l.trim() == "[workspace]");
        (is_workspace && models.is_dir()).then_some(models)
    })
}

/// `NAME.onnx` by the rule of this module, for this process
/// ([`ModelDirs::discover`] then [`ModelDirs::find`]).
pub fn find_model(name: &str) -> Result<PathBuf> {
    ModelDirs::discover().find(name)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::ErrorKind;

    /// A fresh folder under the system's temporary one.
    fn scratch(name: &str) -> PathBuf {
        let dir =
            std::env::temp_dir().join(format!("tactile-models-{}-{name}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        dir
    }

    fn touch(path: &Path) {
        std::fs::create_dir_all(path.parent().unwrap()).unwrap();
        std::fs::write(path, b"model").unwrap();
    }

    /// A prefix with `bin/tactile` and a model in `share/tactile/models`.
    fn installed(root: &Path) -> PathBuf {
        touch(&root.join("bin/tactile"));
        touch(&root.join("share/tactile/models/hhd-sfe-pt.onnx"));
        root.join("bin/tactile")
    }

    #[test]
    fn an_installed_program_finds_the_models_of_its_prefix() {
        let root = scratch("prefix");
        let exe = installed(&root);
        let dirs = ModelDirs::from_places(None, Some(&exe));
        let want = root.join("share/tactile/models/hhd-sfe-pt.onnx");
        assert_eq!(dirs.find("hhd-sfe-pt").unwrap(), want);
        assert_eq!(dirs.find("hhd-sfe-pt.onnx").unwrap(), want);
        std::fs::remove_dir_all(root).ok();
    }

    #[test]
    fn the_environment_comes_first_and_an_empty_value_is_unset() {
        let root = scratch("env");
        let exe = installed(&root.join("prefix"));
        let env = root.join("mine");
        touch(&env.join("hhd-sfe-pt.onnx"));
        let dirs = ModelDirs::from_places(Some(env.clone()), Some(&exe));
        assert_eq!(
            dirs.find("hhd-sfe-pt").unwrap(),
            env.join("hhd-sfe-pt.onnx")
        );
        // A model the variable's folder lacks comes from the next place.
        touch(&root.join("prefix/share/tactile/models/linear-sf.onnx"));
        assert_eq!(
            dirs.find("linear-sf").unwrap(),
            root.join("prefix/share/tactile/models/linear-sf.onnx")
        );
        let dirs = ModelDirs::from_places(Some(PathBuf::new()), Some(&exe));
        assert_eq!(dirs.dirs()[0].path, None);
        std::fs::remove_dir_all(root).ok();
    }

    #[test]
    fn a_build_in_a_workspace_finds_the_source_trees_models() {
        let root = scratch("tree");
        std::fs::write(root.join("Cargo.toml"), "[workspace]\nmembers = []\n").unwrap();
        touch(&root.join("models/hhd-sfe-pt.onnx"));
        for exe in ["target/debug/tactile", "target/release/deps/tactile-0123"] {
            let exe = root.join(exe);
            touch(&exe);
            let dirs = ModelDirs::from_places(None, Some(&exe));
            assert_eq!(dirs.dirs()[2].path.as_deref(), Some(&*root.join("models")));
            assert_eq!(
                dirs.find("hhd-sfe-pt").unwrap(),
                root.join("models/hhd-sfe-pt.onnx")
            );
        }
        // A member crate's manifest is not the workspace's.
        let member = root.join("cli");
        std::fs::create_dir_all(member.join("models")).unwrap();
        std::fs::write(member.join("Cargo.toml"), "[package]\nname = \"x\"\n").unwrap();
        let dirs = ModelDirs::from_places(None, Some(&member.join("tactile")));
        assert_eq!(dirs.dirs()[2].path.as_deref(), Some(&*root.join("models")));
        std::fs::remove_dir_all(root).ok();
    }

    #[test]
    fn not_found_lists_every_place_looked() {
        let root = scratch("missing");
        let exe = installed(&root);
        let env = root.join("elsewhere");
        let dirs = ModelDirs::from_places(Some(env.clone()), Some(&exe));
        let err = dirs.find("nope").unwrap_err();
        assert_eq!(err.kind(), ErrorKind::Io);
        let text = err.to_string();
        assert!(text.starts_with("nope.onnx: "), "{text}");
        assert!(
            text.contains(&format!("TACTILE_MODELS_DIR {}", env.display())),
            "{text}"
        );
        let prefix = root.join("share/tactile/models");
        assert!(
            text.contains(&format!("install prefix {}", prefix.display())),
            "{text}"
        );
        assert!(text.contains("source tree (no workspace"), "{text}");
        let text = ModelDirs::from_places(None, None)
            .find("nope")
            .unwrap_err()
            .to_string();
        assert!(text.contains("TACTILE_MODELS_DIR (not set)"), "{text}");
        assert!(text.contains("executable's path is unknown"), "{text}");
        std::fs::remove_dir_all(root).ok();
    }

    #[test]
    fn names_that_are_paths_are_refused() {
        let dirs = ModelDirs::from_places(None, None);
        for name in [
            "",
            ".onnx",
            "..",
            "../hhd-sfe-pt",
            "models/hhd-sfe-pt.onnx",
            "a\\b",
        ] {
            let err = dirs.find(name).unwrap_err();
            assert_eq!(err.kind(), ErrorKind::InvalidArgument, "{name:?}: {err}");
        }
    }
}
