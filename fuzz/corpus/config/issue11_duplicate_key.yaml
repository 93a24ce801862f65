loop: {voltage_limit: 24, voltage_limit: 9999}
