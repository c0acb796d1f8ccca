//! Body models of the synthetic people: which horizontal runs of colour a figure covers at each
//! height, for the walker, the long coat and the bulky build, with carried objects.
//!
//! Heights are fractions `n` of the figure's standing height. A body is a [`Build`]: where the
//! hips, neck and chin are, how wide legs, torso and arms are, and whether it wears a coat or a
//! hat. The walker's build is the classic figure's, number for number.

use super::scene::{Carry, Figure, Look, Pattern};
use super::style::Body;

/// A horizontal run of one body part on one row: lateral offset and half-width in metres.
#[derive(Debug, Clone, Copy)]
pub(super) struct Part {
    pub offset: f64,
    pub half_width: f64,
    pub colour: [f64; 3],
    /// A check pattern: the second colour and the row band's parity.
    pub checks: Option<([f64; 3], bool)>,
}

/// Proportions of one body model (fractions of the standing height unless said otherwise).
struct Build {
    /// Top of the legs.
    hip: f64,
    /// Bottom of the neck, and its length above the torso.
    neck: f64,
    chin: f64,
    /// Height span of the torso's widening, `neck − hip`, kept as written so the walker's
    /// figures stay exact.
    torso_span: f64,
    /// Arms start here; hands (skin) are below `hands`.
    arms_from: f64,
    hands: f64,
    /// Span over which the arm swing fades towards the shoulder.
    arm_span: f64,
    /// A two-tone shirt changes colour above this height.
    two_tone: f64,
    /// Multipliers of the leg width and the torso width; arm half-width in metres at 1.75 m.
    legs: f64,
    torso: f64,
    arm: f64,
    /// Bottom of a coat that flares from the hips down (none for trousers).
    hem: Option<f64>,
    /// A hat above this height, with a brim.
    hat: Option<f64>,
    /// Head centre and radius.
    head: (f64, f64),
}

const WALKER: Build = Build {
    hip: 0.47,
    neck: 0.82,
    chin: 0.85,
    torso_span: 0.35,
    arms_from: 0.5,
    hands: 0.55,
    arm_span: 0.32,
    two_tone: 0.66,
    legs: 1.0,
    torso: 1.0,
    arm: 0.035,
    hem: None,
    hat: None,
    head: (0.925, 0.075),
};

const COAT: Build = Build {
    legs: 0.85,
    hem: Some(0.22),
    ..WALKER
};

const BULKY: Build = Build {
    hip: 0.40,
    neck: 0.80,
    chin: 0.83,
    torso_span: 0.40,
    arms_from: 0.44,
    hands: 0.49,
    arm_span: 0.36,
    two_tone: 0.62,
    legs: 1.4,
    torso: 1.3,
    arm: 0.05,
    hem: None,
    hat: Some(0.93),
    head: (0.915, 0.085),
};

fn build(body: Body) -> &'static Build {
    match body {
        Body::Walker => &WALKER,
        Body::Coat => &COAT,
        Body::Bulky => &BULKY,
    }
}

fn part(offset: f64, half_width: f64, colour: [f64; 3]) -> Option<Part> {
    Some(Part {
        offset,
        half_width,
        colour,
        checks: None,
    })
}

/// The runs of `f` crossing height `z` metres, while its legs swing by `swing` metres: up to
/// two legs, or torso and arms, or neck, or head, and what it carries there.
pub(super) fn parts(f: &Figure, swing: f64, z: f64) -> [Option<Part>; 4] {
    let b = build(f.body);
    let n = z / f.height;
    let runs = if n < b.hip {
        lower_body(f, b, swing, n)
    } else if n < b.neck {
        upper_body(f, b, swing, z, n)
    } else if n < b.chin {
        [part(0.0, 0.045 * f.height / 1.75, f.look.skin), None, None]
    } else {
        [head(f, b, z, n), None, None]
    };
    // A held box covers the torso: it comes last, so it is painted over it.
    let carried = f.carry.and_then(|c| carried(f, b, c, n));
    [runs[0], runs[1], runs[2], carried]
}

fn lower_body(f: &Figure, b: &Build, swing: f64, n: f64) -> [Option<Part>; 3] {
    let look = &f.look;
    let scale = f.height / 1.75;
    if let Some(hem) = b.hem.filter(|&hem| n >= hem) {
        let flare = 0.78 + 0.25 * (b.hip - n) / (b.hip - hem);
        return [
            part(0.0, f.shoulder * flare, shirt(look, n * f.height, n, b)),
            None,
            None,
        ];
    }
    let lift = 1.0 - n / b.hip;
    let colour = if n < 0.035 {
        [35.0, 30.0, 30.0]
    } else {
        look.pants
    };
    let half_width = scale * (0.05 + 0.025 * n / b.hip) * b.legs;
    let leg = |side: f64| {
        part(
            side * 0.085 * scale * b.legs + side * swing * lift,
            half_width,
            colour,
        )
    };
    [leg(1.0), leg(-1.0), None]
}

fn upper_body(f: &Figure, b: &Build, swing: f64, z: f64, n: f64) -> [Option<Part>; 3] {
    let look = &f.look;
    let scale = f.height / 1.75;
    let colour = shirt(look, z, n, b);
    let mut torso = part(
        0.0,
        f.shoulder * b.torso * (0.78 + 0.22 * (n - b.hip) / b.torso_span),
        colour,
    );
    if look.pattern == Pattern::Checks
        && let Some(t) = torso.as_mut()
    {
        t.checks = Some((look.shirt2, (z / 0.08).floor() as i64 % 2 == 0));
    }
    if n < b.arms_from {
        return [torso, None, None];
    }
    let sleeve = if n < b.hands { look.skin } else { colour };
    let shoulder = f.shoulder * b.torso;
    // Arms swing opposite to the legs.
    let arm = |side: f64| {
        part(
            side * (shoulder + b.arm * scale) - side * 0.6 * swing * (b.neck - n) / b.arm_span,
            b.arm * scale,
            sleeve,
        )
    };
    [torso, arm(1.0), arm(-1.0)]
}

/// The shirt's colour at height `z` (stripes and two-tone follow height).
fn shirt(look: &Look, z: f64, n: f64, b: &Build) -> [f64; 3] {
    match look.pattern {
        Pattern::Stripes if (z / 0.07).floor() as i64 % 2 == 0 => look.shirt2,
        Pattern::TwoTone if n > b.two_tone => look.shirt2,
        _ => look.shirt,
    }
}

fn head(f: &Figure, b: &Build, z: f64, n: f64) -> Option<Part> {
    let scale = f.height / 1.75;
    let look = &f.look;
    let (centre, radius) = (b.head.0 * f.height, b.head.1 * f.height);
    let round = (radius * radius - (z - centre).powi(2))
        .max(0.0)
        .sqrt()
        .max(0.02 * scale);
    match b.hat {
        // A brim just above the hat's base, then the crown.
        Some(hat) if n > hat => {
            let brim = n < hat + 0.015;
            let half = if brim { radius * 1.45 } else { radius * 0.9 };
            part(0.0, half, look.shirt2.map(|c| c * 0.6))
        }
        _ => {
            let colour = if n > 0.95 { look.hair } else { look.skin };
            part(0.0, round, colour)
        }
    }
}

/// A bag at the hip beside the body, or a box held in front of the chest.
fn carried(f: &Figure, b: &Build, carry: Carry, n: f64) -> Option<Part> {
    let scale = f.height / 1.75;
    match carry {
        Carry::Bag { side, colour } if (0.28..0.46).contains(&n) => part(
            side * (f.shoulder * b.torso + 0.07 * scale),
            0.065 * scale,
            colour,
        ),
        Carry::Box { colour } if (b.hip + 0.06..b.hip + 0.2).contains(&n) => {
            part(0.0, f.shoulder * b.torso * 1.1, colour)
        }
        _ => None,
    }
}
