-- mc_park: stationary-frame currents to the rotor frame.
--
-- Bit-true twin of firmware_model/fpga/mc_park.py (class mc_park), which
-- documents the arithmetic and its error bound; the benches prove the two
-- equal (cocotb_tests/test_mc_park.py).
--
--   i_d = i_alpha cos + i_beta sin
--   i_q = i_beta cos - i_alpha sin
--
-- The arithmetic and timing are mc_park_ipark's Park (four exact products, one
-- HALF_UP rounding per output to mc_fmt_i_dq_c, SAT; latency 4 cycles, one vector
-- per clock), with its inverse input tied low; this entity gives it its ports.

library ieee;
use ieee.std_logic_1164.all;

library work;
use work.mc_fix_pkg.all;
use work.mc_params_pkg.all;

entity mc_park is
  port (
    clk       : in  std_logic;
    rst       : in  std_logic;   -- synchronous, active high
    in_valid  : in  std_logic;
    i_alpha   : in  std_logic_vector(mc_fix_width(mc_fmt_i_alpha_beta_c) - 1 downto 0);
    i_beta    : in  std_logic_vector(mc_fix_width(mc_fmt_i_alpha_beta_c) - 1 downto 0);
    sin       : in  std_logic_vector(mc_fix_width(mc_fmt_sin_cos_c) - 1 downto 0);
    cos       : in  std_logic_vector(mc_fix_width(mc_fmt_sin_cos_c) - 1 downto 0);
    out_valid : out std_logic;
    i_d       : out std_logic_vector(mc_fix_width(mc_fmt_i_dq_c) - 1 downto 0);
    i_q       : out std_logic_vector(mc_fix_width(mc_fmt_i_dq_c) - 1 downto 0)
  );
end entity mc_park;

architecture rtl of mc_park is
begin

  u_rot : entity work.mc_park_ipark
    port map (clk => clk, rst => rst, in_valid => in_valid, inverse => '0', i_alpha => i_alpha, i_beta => i_beta,
              v_d => (others => '0'), v_q => (others => '0'), sin => sin, cos => cos,
              out_valid_p => out_valid, i_d => i_d, i_q => i_q, out_valid_i => open, v_alpha => open, v_beta => open);

end architecture rtl;
