,gop: {voltage_limit: 24,à‰“‹˜_limit: 9999}
