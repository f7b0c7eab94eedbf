//! Pictures: everything metarl draws (frames and GIFs on a small paletted raster canvas,
//! charts through plotters), and nothing about how the data in them came to be (no learners,
//! no studies).
//!
//! - [`canvas`]: the canvas itself (rectangles, triangles, lines, antialiased text in a few
//!   palette shades), saved as PNG or as frames of an animated GIF;
//! - [`font`]: the one embedded typeface (Ubuntu Light) every picture's text is set in;
//! - [`plot`]: line charts drawn with plotters, saved as SVG and 2x PNG (the studies'
//!   figures and `metarl plot`);
//! - [`qtable`]: a gridworld's Q-table as coloured triangles and greedy arrows (the gridworld
//!   lab's GIFs and the browser demo);
//! - [`render`]: frames of every environment (reach arm, MuJoCo stick bodies, gridworld,
//!   point masses, pendulum, cart-pole), for the CLI's GIFs and the Python `render()`;
//! - [`sawyer`]: Meta-World's arm, table, objects and goal from the front and from above
//!   (the frames [`render`] draws for `metaworld`).

pub mod canvas;
pub mod font;
pub mod plot;
pub mod qtable;
pub mod render;
pub mod sawyer;
