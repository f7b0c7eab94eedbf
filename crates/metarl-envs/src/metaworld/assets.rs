//! Where Meta-World's scene files come from: the `metaworld` Python package (version
//! [`VERSION`], MIT licence) that `scripts/setup.sh` installs. Nothing is copied into this
//! repository; the scenes are read from the installed package at run time.
//!
//! Looked up in order: `$METARL_METAWORLD_ASSETS` (a folder holding `sawyer_xyz/`), the
//! site-packages of the active `$VIRTUAL_ENV`, then of the `.venv` of the workspace this
//! binary was built in. The package's `dist-info` folder says which version it is; another
//! version is refused, since the task definitions here follow [`VERSION`]'s scenes.

use metarl_core::{Error, Result};
use std::path::{Path, PathBuf};
use std::sync::OnceLock;

/// The Meta-World release whose scenes and task definitions metarl follows.
pub const VERSION: &str = "3.1.1";

/// The folder holding `sawyer_xyz/*.xml`, `objects/` and `scene/`, found once per process.
pub fn folder() -> Result<&'static Path> {
    static FOUND: OnceLock<std::result::Result<PathBuf, String>> = OnceLock::new();
    match FOUND.get_or_init(locate) {
        Ok(p) => Ok(p.as_path()),
        Err(e) => Err(Error::Usage(e.clone())),
    }
}

/// The path of one scene file, e.g. `scene("sawyer_push_v3.xml")`.
pub fn scene(file: &str) -> Result<PathBuf> {
    let p = folder()?.join("sawyer_xyz").join(file);
    if p.is_file() {
        Ok(p)
    } else {
        Err(Error::Usage(format!(
            "Meta-World scene {} is missing; reinstall with `bash scripts/setup.sh`",
            p.display()
        )))
    }
}

const SET_UP: &str = "run `bash scripts/setup.sh` (it installs metaworld==3.1.1 into .venv), \
                      or set METARL_METAWORLD_ASSETS to the `metaworld/assets` folder of a \
                      metaworld 3.1.1 installation";

fn locate() -> std::result::Result<PathBuf, String> {
    if let Some(dir) = std::env::var_os("METARL_METAWORLD_ASSETS") {
        let dir = PathBuf::from(dir);
        return if dir.join("sawyer_xyz").is_dir() {
            Ok(dir)
        } else {
            Err(format!(
                "METARL_METAWORLD_ASSETS={} has no sawyer_xyz/ folder: {SET_UP}",
                dir.display()
            ))
        };
    }
    let mut venvs = Vec::new();
    if let Some(v) = std::env::var_os("VIRTUAL_ENV") {
        venvs.push(PathBuf::from(v));
    }
    venvs.push(Path::new(env!("CARGO_MANIFEST_DIR")).join("../../.venv"));
    let mut wrong = None;
    for venv in &venvs {
        for site in site_packages(venv) {
            if !site.join("metaworld/assets/sawyer_xyz").is_dir() {
                continue;
            }
            match installed_version(&site) {
                Some(v) if v == VERSION => return Ok(site.join("metaworld/assets")),
                other => wrong = Some((site, other)),
            }
        }
    }
    Err(match wrong {
        Some((site, v)) => format!(
            "the metaworld package in {} is version {}, metarl follows {VERSION}: {SET_UP}",
            site.display(),
            v.as_deref().unwrap_or("unknown")
        ),
        None => format!(
            "Meta-World's scene files were not found (no metaworld package in {}): {SET_UP}",
            venvs
                .iter()
                .map(|v| v.display().to_string())
                .collect::<Vec<_>>()
                .join(" or ")
        ),
    })
}

/// `lib/python3.*/site-packages` folders of a venv.
fn site_packages(venv: &Path) -> Vec<PathBuf> {
    let Ok(entries) = std::fs::read_dir(venv.join("lib")) else {
        return Vec::new();
    };
    let mut out: Vec<PathBuf> = entries
        .flatten()
        .map(|e| e.path().join("site-packages"))
        .filter(|p| p.is_dir())
        .collect();
    out.sort();
    out
}

/// The version in the name of `site/metaworld-<version>.dist-info`.
fn installed_version(site: &Path) -> Option<String> {
    std::fs::read_dir(site).ok()?.flatten().find_map(|e| {
        let name = e.file_name().into_string().ok()?;
        let rest = name.strip_prefix("metaworld-")?;
        Some(rest.strip_suffix(".dist-info")?.to_string())
    })
}
