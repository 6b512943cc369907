"""The command line: `main` (the parser and `simulate`, `report`), the subcommands
(`sitl`: plant, controller, up, impair, router, secure; `up`: the flight of `quadctl up`;
`client`: send, watch; `campaign`: campaign, tune, replays) and the options they share
(`options`). Imports run one way: main → subcommands → options."""
