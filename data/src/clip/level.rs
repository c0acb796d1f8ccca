//! How much to augment, by name: `off`, `light` or `full`, as command lines and checkpoints
//! spell it. Checkpoints from before the names stored a boolean, which still reads: `true` as
//! `light` (what it meant then) and `false` as `off`.

use std::fmt;
use std::str::FromStr;

use serde::de::{self, Deserializer, Visitor};
use serde::{Deserialize, Serialize, Serializer};

use super::AugmentConfig;

/// A preset of [`AugmentConfig`].
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default)]
pub enum AugmentLevel {
    /// No augmentation ([`AugmentConfig::none`]).
    Off,
    /// Roll, mirror and colour jitter ([`AugmentConfig::default`]), the default.
    #[default]
    Light,
    /// Light, plus zoom, blur, noise, JPEG and cut-out ([`AugmentConfig::full`]).
    Full,
}

impl AugmentLevel {
    /// Every level, weakest first.
    pub const ALL: [Self; 3] = [Self::Off, Self::Light, Self::Full];

    /// The settings of this level.
    pub fn config(self) -> AugmentConfig {
        match self {
            Self::Off => AugmentConfig::none(),
            Self::Light => AugmentConfig::default(),
            Self::Full => AugmentConfig::full(),
        }
    }

    /// The level's name as command lines and checkpoints spell it.
    pub fn name(self) -> &'static str {
        match self {
            Self::Off => "off",
            Self::Light => "light",
            Self::Full => "full",
        }
    }
}

impl fmt::Display for AugmentLevel {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

impl FromStr for AugmentLevel {
    type Err = String;

    fn from_str(s: &str) -> Result<Self, String> {
        Self::ALL
            .into_iter()
            .find(|level| level.name() == s)
            .ok_or_else(|| {
                format!("unknown augmentation level `{s}` (expected off, light or full)")
            })
    }
}

impl Serialize for AugmentLevel {
    fn serialize<S: Serializer>(&self, serializer: S) -> Result<S::Ok, S::Error> {
        serializer.serialize_str(self.name())
    }
}

impl<'de> Deserialize<'de> for AugmentLevel {
    fn deserialize<D: Deserializer<'de>>(deserializer: D) -> Result<Self, D::Error> {
        deserializer.deserialize_any(LevelVisitor)
    }
}

/// Reads a level's name, or the boolean of older checkpoints.
struct LevelVisitor;

impl Visitor<'_> for LevelVisitor {
    type Value = AugmentLevel;

    fn expecting(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str("an augmentation level: off, light, full, or a boolean (true = light)")
    }

    fn visit_bool<E: de::Error>(self, on: bool) -> Result<AugmentLevel, E> {
        Ok(if on {
            AugmentLevel::Light
        } else {
            AugmentLevel::Off
        })
    }

    fn visit_str<E: de::Error>(self, name: &str) -> Result<AugmentLevel, E> {
        name.parse().map_err(E::custom)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn names_parse_and_print() {
        for level in AugmentLevel::ALL {
            assert_eq!(level.to_string().parse::<AugmentLevel>(), Ok(level));
        }
        let err = "heavy".parse::<AugmentLevel>().unwrap_err();
        assert!(
            err.contains("heavy") && err.contains("off, light or full"),
            "{err}"
        );
        assert_eq!(AugmentLevel::Light.config(), AugmentConfig::default());
        assert_eq!(AugmentLevel::Off.config(), AugmentConfig::none());
        assert_eq!(AugmentLevel::Full.config(), AugmentConfig::full());
        assert_eq!(AugmentLevel::default().config(), AugmentConfig::default());
    }

    #[test]
    fn serde_reads_names_and_old_booleans() {
        for level in AugmentLevel::ALL {
            let json = serde_json::to_string(&level).unwrap();
            assert_eq!(json, format!("\"{level}\""));
            assert_eq!(serde_json::from_str::<AugmentLevel>(&json).unwrap(), level);
        }
        let read = |json: &str| serde_json::from_str::<AugmentLevel>(json);
        assert_eq!(read("true").unwrap(), AugmentLevel::Light);
        assert_eq!(read("false").unwrap(), AugmentLevel::Off);
        #[derive(Serialize, Deserialize, PartialEq, Debug)]
        struct Saved {
            augment: AugmentLevel,
        }
        let old: Saved = serde_json::from_str(r#"{"augment": true}"#).unwrap();
        assert_eq!(old.augment, AugmentLevel::Light);
        let again: Saved = serde_json::from_str(&serde_json::to_string(&old).unwrap()).unwrap();
        assert_eq!(again, old);
        let err = read("\"max\"").unwrap_err().to_string();
        assert!(err.contains("off, light or full"), "{err}");
        assert!(read("3").is_err());
    }
}
