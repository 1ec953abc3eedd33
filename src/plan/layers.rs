//! Layer name → role, by case-insensitive glob patterns.

use serde::{Deserialize, Serialize};

/// What an entity on a layer stands for.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Role {
    /// A wall built during the sequence.
    Wall,
    /// A retro-reflective column.
    Reflector,
    /// A planned robot station.
    Station,
    /// A structure that is always there.
    Fixed,
}

/// Role → glob patterns (`*` and `?`, case-insensitive), as in the task file's `[layers]`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct LayerRoles {
    /// Wall layers; default `*WALL*`.
    pub walls: Vec<String>,
    /// Reflector layers; default `*REFLECT*`.
    pub reflectors: Vec<String>,
    /// Station layers; default `*STATION*`.
    pub stations: Vec<String>,
    /// Fixed-structure layers; default `*COLUMN*`, `*FIXED*`.
    pub fixed: Vec<String>,
}

impl Default for LayerRoles {
    fn default() -> Self {
        LayerRoles {
            walls: vec!["*WALL*".into()],
            reflectors: vec!["*REFLECT*".into()],
            stations: vec!["*STATION*".into()],
            fixed: vec!["*COLUMN*".into(), "*FIXED*".into()],
        }
    }
}

/// The part of a layer name that carries its meaning: bound-xref names such as
/// `xref-Foo$0$A-WALL` keep only what follows the last `$`.
pub fn normalise_layer_name(name: &str) -> &str {
    name.rsplit('$').next().unwrap_or(name)
}

impl LayerRoles {
    /// Checks every pattern; returns the first invalid one with the reason.
    pub fn validate(&self) -> Result<(), String> {
        for p in self.all_patterns() {
            glob::Pattern::new(p).map_err(|e| format!("layer pattern `{p}`: {e}"))?;
        }
        Ok(())
    }

    fn all_patterns(&self) -> impl Iterator<Item = &String> {
        self.reflectors
            .iter()
            .chain(&self.stations)
            .chain(&self.fixed)
            .chain(&self.walls)
    }

    /// The role of a layer. Reflectors, stations and fixed structures are tried
    /// before walls, so that `EXISTING-WALL-FIXED` is fixed, not built.
    pub fn role_of(&self, layer: &str) -> Option<Role> {
        let name = normalise_layer_name(layer);
        let opts = glob::MatchOptions {
            case_sensitive: false,
            require_literal_separator: false,
            require_literal_leading_dot: false,
        };
        let hit = |pats: &[String]| {
            pats.iter().any(|p| {
                glob::Pattern::new(p)
                    .map(|g| g.matches_with(name, opts) || g.matches_with(layer, opts))
                    .unwrap_or(false)
            })
        };
        [
            (Role::Reflector, &self.reflectors),
            (Role::Station, &self.stations),
            (Role::Fixed, &self.fixed),
            (Role::Wall, &self.walls),
        ]
        .into_iter()
        .find(|(_, pats)| hit(pats))
        .map(|(r, _)| r)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn default_roles_match_case_insensitively() {
        let r = LayerRoles::default();
        assert_eq!(r.role_of("A-Wall"), Some(Role::Wall));
        assert_eq!(r.role_of("reflectors"), Some(Role::Reflector));
        assert_eq!(r.role_of("S-COLUMN"), Some(Role::Fixed));
        assert_eq!(r.role_of("Stations"), Some(Role::Station));
        assert_eq!(r.role_of("A-DOOR"), None);
    }

    #[test]
    fn bound_xref_names_match_on_last_part() {
        let r = LayerRoles {
            walls: vec!["A-WALL".into()],
            ..LayerRoles::default()
        };
        assert_eq!(
            r.role_of("xref-Bishop-Overland-08$0$A-WALL"),
            Some(Role::Wall)
        );
        assert_eq!(r.role_of("xref-Bishop-Overland-08$0$A-WALLX"), None);
        assert_eq!(normalise_layer_name("a$0$b"), "b");
    }

    #[test]
    fn fixed_wins_over_wall() {
        let r = LayerRoles::default();
        assert_eq!(r.role_of("EXISTING-WALL-FIXED"), Some(Role::Fixed));
    }

    #[test]
    fn invalid_pattern_is_reported() {
        let r = LayerRoles {
            walls: vec!["[".into()],
            ..LayerRoles::default()
        };
        assert!(r.validate().unwrap_err().contains("`[`"));
    }
}
